# Offline evaluation of the engine on recorded logs (panoloc-eval); core and hw only, no gRPC.
add_library(panoloc_tools
  eval_args.cc
  eval_map.cc
  eval_pairs.cc
  eval_relocalize.cc
)
add_library(panoloc::tools ALIAS panoloc_tools)
target_link_libraries(panoloc_tools PUBLIC panoloc::core panoloc::hw absl::status absl::statusor
  absl::strings absl::str_format)
panoloc_set_warnings(panoloc_tools)

add_executable(panoloc-eval eval_main.cc)
target_link_libraries(panoloc-eval PRIVATE panoloc::tools)
panoloc_set_warnings(panoloc-eval)
