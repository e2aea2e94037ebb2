# granular_testing: helpers for statistical validation tests (docs/testing.md):
# measurements with block-averaged errors, "within n sigma" comparisons, chi^2
# and KS goodness of fit, ratio and weighted estimators, and a scene run with
# estimators. The library is std-only in its interface (GSL is private);
# granular/testing.hpp adds the GoogleTest assertions and matchers, hence
# GTest::gtest and GTest::gmock in the interface.
add_library(granular_testing SHARED
  src/statistics.cpp
  src/run.cpp
)
add_library(granular::testing ALIAS granular_testing)
target_include_directories(granular_testing PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(granular_testing
  PUBLIC granular::estimators GTest::gtest GTest::gmock
  PRIVATE GSL::gsl)
set_target_properties(granular_testing PROPERTIES
  POSITION_INDEPENDENT_CODE ON
  EXPORT_NAME testing)

include(GNUInstallDirs)
# Its own export set: find_package(granular COMPONENTS testing) needs GTest,
# the rest of the package does not.
install(TARGETS granular_testing EXPORT granularTestingTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(EXPORT granularTestingTargets NAMESPACE granular::
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/granular)
install(FILES include/granular/testing.hpp DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/granular)
install(DIRECTORY include/granular/testing DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/granular)
