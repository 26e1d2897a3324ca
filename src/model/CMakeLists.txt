# model: the family table (families.json, compiled in), the encoders,
# matching, the decoders and reading a pose.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS families.json)  # edits reconfigure
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/families.json CCVPE_FAMILIES_JSON)
configure_file(families_json.cpp.in ${CMAKE_CURRENT_BINARY_DIR}/families_json.cpp @ONLY)
ccvpe_add_layer(model
  family.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/families_json.cpp
  efficientnet.cpp
  matching.cpp
  model.cpp
  pose.cpp
  weight_cache.cpp
)
set_source_files_properties(weight_cache.cpp PROPERTIES COMPILE_DEFINITIONS CCVPE_VERSION="${PROJECT_VERSION}")
target_link_libraries(ccvpe_model PUBLIC ccvpe_format ccvpe_image ccvpe_runtime ccvpe_base
  PRIVATE nlohmann_json::nlohmann_json)
