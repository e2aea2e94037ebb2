add_library(granular SHARED
  src/scene.cpp
  src/engine.cpp
  src/engine_impl.cpp
  src/dispatch.cpp
  src/compress.cpp
  src/engine_state.cpp
  src/rest.cpp
  src/atomic_file.cpp
)
add_library(granular::granular ALIAS granular)
target_include_directories(granular PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# toml++ is compiled into scene.cpp header-only, with its internal checks
# throwing (src/toml_checked.hpp): only its headers are used, not Debian's
# libtomlplusplus.so, whose NDEBUG build turns them into assumptions.
target_include_directories(granular PRIVATE $<TARGET_PROPERTY:tomlplusplus::tomlplusplus,INTERFACE_INCLUDE_DIRECTORIES>)
set_target_properties(granular PROPERTIES POSITION_INDEPENDENT_CODE ON VISIBILITY_INLINES_HIDDEN ON)
# Nothing here relies on interposing the library's own functions; without this
# flag -fPIC keeps every call to an exported function (the event heap's, the
# cell list's) an indirect call through the PLT, never inlined.
target_compile_options(granular PRIVATE -fno-semantic-interposition)

include(GNUInstallDirs)
install(TARGETS granular EXPORT granularTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/granular DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
