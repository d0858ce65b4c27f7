# Benchmarks are built with the project but never run by the tests; run them by hand, e.g.
#   ./build/bench/extraction_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
add_executable(extraction_bench extraction_bench.cc)
target_link_libraries(extraction_bench PRIVATE panoloc::core panoloc::hw benchmark::benchmark)
target_compile_definitions(extraction_bench PRIVATE PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
panoloc_set_warnings(extraction_bench)

add_executable(matcher_bench matcher_bench.cc)
target_link_libraries(matcher_bench PRIVATE panoloc::core panoloc::hw benchmark::benchmark)
panoloc_set_warnings(matcher_bench)

# Arrival-to-delivery latency of poses, and GetStatus latency idle and under BEST_MATCH load, over
# a real loopback server (10 benchmarks, about 1 min).
add_executable(service_bench service_bench.cc)
target_link_libraries(service_bench PRIVATE panoloc::server panoloc::client panoloc::hw
  benchmark::benchmark)
panoloc_set_warnings(service_bench)

add_executable(engine_bench engine_bench.cc)
target_link_libraries(engine_bench PRIVATE panoloc::core panoloc::hw benchmark::benchmark)
target_compile_definitions(engine_bench PRIVATE PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
panoloc_set_warnings(engine_bench)

# Batch throughput (scans/s) on the Intel log over a real loopback server, per mode (about 1 min).
add_executable(batch_bench batch_bench.cc loopback_service.cc)
target_link_libraries(batch_bench PRIVATE panoloc::server panoloc::client benchmark::benchmark)
target_compile_definitions(batch_bench PRIVATE PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
panoloc_set_warnings(batch_bench)

# Full re-optimisation of a 10,000-node pose graph with Ceres on one core (issue 15: <= 2 s).
add_executable(pose_graph_bench pose_graph_bench.cc ${PROJECT_SOURCE_DIR}/tests/core/pose_graph_testing.cc)
target_link_libraries(pose_graph_bench PRIVATE panoloc::core benchmark::benchmark)
panoloc_set_warnings(pose_graph_bench)

# Verified Relocalize over a real loopback server against the map of the Intel log's even
# keyframes, 1 and 2 matching threads (issue 16; about 30 s with the full log).
add_executable(relocalize_bench relocalize_bench.cc)
target_link_libraries(relocalize_bench PRIVATE panoloc::server panoloc::client panoloc::hw
  benchmark::benchmark)
target_compile_definitions(relocalize_bench PRIVATE PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
panoloc_set_warnings(relocalize_bench)

# OptimizeMap and ListNodes with the scans over a real loopback server on the map of a MAPPING
# job of the Intel log with its raw odometry (issue 15; about 1 min with the full log).
add_executable(optimize_map_bench optimize_map_bench.cc loopback_service.cc)
target_link_libraries(optimize_map_bench PRIVATE panoloc::server panoloc::client panoloc::tools
  benchmark::benchmark)
target_compile_definitions(optimize_map_bench PRIVATE PANOLOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
panoloc_set_warnings(optimize_map_bench)
