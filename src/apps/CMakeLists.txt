# apps: what users do with estimates: reports, hypotheses, tracking, the
# Localizer (the vehicle loop), evaluation, pictures.
ccvpe_add_layer(apps
  report.cpp
  localizer.cpp
  hypotheses.cpp
  tracking.cpp
  evaluation.cpp
  viz.cpp
)
target_link_libraries(ccvpe_apps PUBLIC ccvpe_maps ccvpe_model nlohmann_json::nlohmann_json PRIVATE Eigen3::Eigen)
target_compile_definitions(ccvpe_apps PRIVATE EIGEN_DONT_PARALLELIZE)
# The reference's metrics round every product and sum on their own, as
# Python does: no fused multiply-adds.
set_source_files_properties(evaluation.cpp PROPERTIES COMPILE_OPTIONS $<$<CXX_COMPILER_ID:GNU,Clang>:-ffp-contract=off>)
