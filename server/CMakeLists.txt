# The main job until the gRPC server lands: segment extraction on a recorded log.
add_executable(panoloc-extract extract_main.cc)
target_link_libraries(panoloc-extract PRIVATE panoloc::core panoloc::hw absl::flags
  absl::flags_parse absl::flags_usage absl::str_format)
panoloc_set_warnings(panoloc-extract)

# Simulator: any scenario to a CARMEN log plus TUM ground truth (hw/README.md).
add_executable(panoloc-sim sim_main.cc)
target_link_libraries(panoloc-sim PRIVATE panoloc::hw absl::flags absl::flags_parse
  absl::flags_usage absl::str_format)
panoloc_set_warnings(panoloc-sim)
