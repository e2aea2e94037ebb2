// granular — the public API in one include: scenes, the engine, observers,
// the event records they receive, the state seam. Files (streams,
// checkpoints, results) are granular::io: granular/io.hpp.
#pragma once

#include "granular/compress.hpp"
#include "granular/dispatch.hpp"
#include "granular/engine.hpp"
#include "granular/events.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"
#include "granular/engine_state.hpp"
#include "granular/vec.hpp"
#include "granular/version.hpp"
