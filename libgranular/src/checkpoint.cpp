// checkpoint: see engine.cpp
