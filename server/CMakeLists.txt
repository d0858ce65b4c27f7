# Segment extraction on a recorded log, printed (a tool for inspecting logs).
add_executable(panoloc-extract extract_main.cc)
target_link_libraries(panoloc-extract PRIVATE panoloc::core panoloc::hw absl::flags
  absl::flags_parse absl::flags_usage absl::str_format)
panoloc_set_warnings(panoloc-extract)

# Simulator: any scenario to a CARMEN log plus TUM ground truth (hw/README.md).
add_executable(panoloc-sim sim_main.cc)
target_link_libraries(panoloc-sim PRIVATE panoloc::hw absl::flags absl::flags_parse
  absl::flags_usage absl::str_format)
panoloc_set_warnings(panoloc-sim)

# The gRPC layer: services, pipeline, conversions (issue 6).
find_package(gRPC CONFIG REQUIRED)
add_library(panoloc_server
  auth.cc
  batch_runner.cc
  batch_service.cc
  conversions.cc
  core_backend.cc
  executor.cc
  grpc_server.cc
  services.cc
  setup.cc
)
add_library(panoloc::server ALIAS panoloc_server)
target_link_libraries(panoloc_server PUBLIC panoloc::core panoloc::hw panoloc::storage
  panoloc::proto gRPC::grpc++ gRPC::grpc++_reflection absl::synchronization absl::time
  absl::strings absl::status absl::statusor)
panoloc_set_warnings(panoloc_server)

add_executable(panoloc-server server_main.cc)
target_link_libraries(panoloc-server PRIVATE panoloc::server absl::flags absl::flags_parse
  absl::flags_usage)
panoloc_set_warnings(panoloc-server)
