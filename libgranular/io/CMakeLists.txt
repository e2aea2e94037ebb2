# granular_io (granular::io): every file the toolkit writes or reads, on one
# small HDF5 layer (src/h5.hpp): event streams, checkpoints, results files.
# The engine reaches it only through Engine::capture_state / restore; the
# estimators only through their named arrays.
add_library(granular_io SHARED
  src/h5.cpp
  src/checkpoint.cpp
  src/stream_writer.cpp
  src/stream_reader.cpp
  src/stream_replay.cpp
  src/stream_verify.cpp
  src/results.cpp
  src/file_kind.cpp
)
add_library(granular::io ALIAS granular_io)
target_include_directories(granular_io PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# zlib: the stream reader inflates deflated chunks itself (stream_reader.cpp).
find_package(ZLIB REQUIRED)
target_link_libraries(granular_io
  PUBLIC granular::granular granular::estimators
  PRIVATE hdf5::hdf5 ZLIB::ZLIB nlohmann_json::nlohmann_json)
set_target_properties(granular_io PROPERTIES
  POSITION_INDEPENDENT_CODE ON VISIBILITY_INLINES_HIDDEN ON EXPORT_NAME io)
target_compile_options(granular_io PRIVATE -fno-semantic-interposition)

include(GNUInstallDirs)
install(TARGETS granular_io EXPORT granularTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/granular DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
