add_library(panoloc_hw
  carmen_log.cc
  polygon_world.cc
)
add_library(panoloc::hw ALIAS panoloc_hw)
target_link_libraries(panoloc_hw PUBLIC panoloc::core ZLIB::ZLIB absl::status absl::statusor
  absl::strings absl::str_format)
panoloc_set_warnings(panoloc_hw)
