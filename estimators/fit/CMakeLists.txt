# granular_fit: statistical fits of the estimators' results:
# power-law tails (maximum likelihood with KS-selected x_min, censoring, group
# bootstrap, goodness of fit, likelihood ratios; binned likelihood), the
# paper's survival model, and the conductivity kappa with errors in both
# variables. Public headers are std-only; Ceres and GSL are private.
add_library(granular_fit SHARED
  src/common.cpp
  src/tail.cpp
  src/powerlaw.cpp
  src/powerlaw_binned.cpp
  src/powerlaw_compare.cpp
  src/survival_model.cpp
  src/conductivity.cpp
)
add_library(granular::fit ALIAS granular_fit)
target_include_directories(granular_fit PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(granular_fit PRIVATE Ceres::ceres GSL::gsl)
set_target_properties(granular_fit PROPERTIES
  POSITION_INDEPENDENT_CODE ON
  EXPORT_NAME fit)

include(GNUInstallDirs)
install(TARGETS granular_fit EXPORT granularTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY include/granular/fit DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/granular)

# Fit times for 10^7 free-time samples (docs/fits.md, docs/performance.md).
if(GRANULAR_BUILD_TOOLS)
  add_executable(granular_fit_bench bench/fit_bench.cpp)
  target_link_libraries(granular_fit_bench PRIVATE granular::fit)
endif()
