add_library(panoloc_hw
  carmen_log.cc
  odometry_interpolation.cc
  platform.cc
  plrf_model.cc
  polygon_world.cc
  replay_scanner.cc
  scanner.cc
  scenario.cc
  scene.cc
  sensor_models.cc
  sensor_render.cc
  sim_recording.cc
  sim_scanner.cc
  sim_scenario.cc
)
add_library(panoloc::hw ALIAS panoloc_hw)
target_link_libraries(panoloc_hw PUBLIC panoloc::core ZLIB::ZLIB absl::status absl::statusor
  absl::strings absl::str_format absl::synchronization absl::time)
panoloc_set_warnings(panoloc_hw)
