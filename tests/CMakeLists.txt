# One test executable per source folder; every test is registered with CTest.
function(panoloc_add_test name)
  cmake_parse_arguments(ARG "SERIAL" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  panoloc_set_warnings(${name})
  if(ARG_SERIAL)
    # A test that measures the service's rate must not share the cores with other tests.
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES RUN_SERIAL TRUE)
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endif()
endfunction()

panoloc_add_test(core_test
  SOURCES
    core/correlative_search_test.cc
    core/engine_chained_test.cc
    core/engine_links_test.cc
    core/engine_recognition_test.cc
    core/engine_test.cc
    core/engine_tracker_test.cc
    core/filters_test.cc
    core/graph_map_test.cc
    core/line_segment_test.cc
    core/loop_closure_test.cc
    core/loop_closure_presets_test.cc
    core/place_signature_test.cc
    core/point_matcher_test.cc
    core/pose2_test.cc
    core/scan_test.cc
    core/similarity_test.cc
    core/relative_localization_test.cc
    core/relocalization_test.cc
    core/relocalization_testing.cc
    core/render_testing.cc
    core/segment_extractor_test.cc
    core/verified_match_test.cc
    core/verified_relocalization_test.cc
  LIBS panoloc::core panoloc::hw
)

panoloc_add_test(hw_test
  SOURCES
    hw/aliasing_scenario_test.cc
    hw/carmen_log_test.cc
    hw/odometry_interpolation_test.cc
    hw/platform_test.cc
    hw/plrf_model_test.cc
    hw/replay_scanner_test.cc
    hw/scenario_test.cc
    hw/sensor_models_test.cc
    hw/sim_recording_test.cc
    hw/sim_scanner_test.cc
  LIBS panoloc::hw
)

panoloc_add_test(matcher_test
  SOURCES
    core/dp_matcher_test.cc
    core/second_shift_test.cc
  LIBS panoloc::core panoloc::hw
)

# The occupancy grid export (map_server PGM + YAML) on synthetic rooms with known walls.
panoloc_add_test(occupancy_grid_test
  SOURCES
    core/occupancy_grid_test.cc
  LIBS panoloc::core
)

# The pose-graph optimiser (Ceres) on synthetic graphs with known truth.
panoloc_add_test(pose_graph_test
  SOURCES
    core/pose_graph_test.cc
    core/pose_graph_testing.cc
  LIBS panoloc::core
)

panoloc_add_test(real_log_test
  SOURCES
    core/segment_extractor_real_logs_test.cc
    core/engine_real_logs_test.cc
    core/relocalization_real_logs_test.cc
    core/relocalization_testing.cc
  LIBS panoloc::core panoloc::hw
)

panoloc_add_test(storage_test
  SOURCES
    storage/global_poses_test.cc
    storage/job_store_test.cc
    storage/map_store_crash_test.cc
    storage/map_store_test.cc
    storage/scan_codec_test.cc
  LIBS panoloc::storage
)

panoloc_add_test(scenario_test
  SOURCES
    core/engine_scenario_test.cc
    core/relocalization_testing.cc
  LIBS panoloc::core panoloc::hw panoloc::storage
)

# The gRPC service: handler tests against a fake backend and end-to-end tests over loopback.
panoloc_add_test(server_test
  SOURCES
    server/batch_busy_test.cc
    server/batch_crash_test.cc
    server/batch_end_to_end_test.cc
    server/conversions_test.cc
    server/core_backend_test.cc
    server/end_to_end_test.cc
    server/fan_out_test.cc
    server/map_archive_test.cc
    server/relocalize_end_to_end_test.cc
    server/request_bounds_end_to_end_test.cc
    server/security_test.cc
    server/services_test.cc
  LIBS panoloc::server panoloc::client
)

# The client: the text forms of poses, the SVG map renderer, and `panoloc map render` against a
# real loopback server.
panoloc_add_test(client_test
  SOURCES
    client/map_archive_end_to_end_test.cc
    client/cli_testing.cc
    client/global_map_end_to_end_test.cc
    client/live_lab_map.cc
    client/map_render_end_to_end_test.cc
    client/map_svg_test.cc
    client/output_test.cc
    client/poses_tum_end_to_end_test.cc
    client/relocalize_log_end_to_end_test.cc
  LIBS panoloc::client panoloc::server
)
target_compile_definitions(client_test PRIVATE PANOLOC_CLI="$<TARGET_FILE:panoloc>")
add_dependencies(client_test panoloc)

# OptimizeMap over a real loopback server on a map made by a batch MAPPING job of the Intel
# excerpt with its raw odometry (chained as panoloc-eval does, hence panoloc::tools).
panoloc_add_test(optimize_map_test
  SOURCES
    server/optimize_map_end_to_end_test.cc
  LIBS panoloc::server panoloc::client panoloc::tools
)

# The bounded load test of the service: 50 pose subscribers and 4 batch jobs for 30 s over a real
# loopback server (also run under AddressSanitizer in CI), alone: its rate must not depend on what
# other tests run beside it (CI once kept 4.4 of 5 scans/s under ASan beside the Radish evaluation).
panoloc_add_test(load_test SERIAL
  SOURCES
    server/load_test.cc
  LIBS panoloc::server panoloc::client panoloc::hw
)

# panoloc-eval's library: raw odometry chaining, pair scoring, the intel excerpt end to end.
panoloc_add_test(tools_test
  SOURCES
    tools/eval_accuracy_test.cc
    tools/eval_args_test.cc
    tools/eval_map_test.cc
    tools/eval_pairs_test.cc
    tools/eval_relocalize_test.cc
    tools/reference_audit_test.cc
    core/render_testing.cc
  LIBS panoloc::tools
)
