add_library(panoloc_core
  correlative_search.cc
  dp_matcher.cc
  engine.cc
  engine_chained.cc
  engine_links.cc
  engine_verify.cc
  filters.cc
  graph_map.cc
  line_segment.cc
  loop_closure.cc
  loop_closure_presets.cc
  matcher_internal.cc
  occupancy_grid.cc
  place_signature.cc
  similarity.cc
  point_matcher.cc
  pose2.cc
  pose_graph.cc
  pose_graph_consistency.cc
  pose_graph_optimizer.cc
  reference_matcher.cc
  relative_localization.cc
  second_shift.cc
  segment_extractor.cc
  scan.cc
  scan_points.cc
  verified_match.cc
  verified_relocalization.cc
)
add_library(panoloc::core ALIAS panoloc_core)
target_include_directories(panoloc_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(panoloc_core PUBLIC
  Eigen3::Eigen
  absl::status
  absl::statusor
  absl::strings
  absl::str_format
  absl::raw_logging_internal
  absl::flat_hash_map
  Threads::Threads
)
# Ceres Solver for the pose-graph optimiser (pose_graph_optimizer.cc). Linked to panoloc_core
# rather than to a library of its own, so that core stays one target (one library per folder)
# and the optimiser can use Pose2 and the graph types without a cycle between targets. PRIVATE:
# only that .cc includes Ceres, no public header does, so nothing above core compiles against
# Ceres or sees its glog macros (CMake still adds the library to the link of dependants, as
# panoloc_core is static).
target_link_libraries(panoloc_core PRIVATE Ceres::ceres)
panoloc_set_warnings(panoloc_core)
# The matcher's inner loops are short, fixed-shape loops over a few dozen cells: unrolling them
# measurably helps (bench/matcher_bench, about 4%), and std::sqrt need not set errno there.
# Clearing small per-segment tables with plain stores rather than calls to memset (GCC turns
# such loops into memset otherwise) saves the calls and their size-dependent branches. None of
# these changes a result. The AVX2 kernels in dp_matcher.cc need no flag: they are compiled for
# AVX2 per function and chosen at run time.
set(panoloc_matcher_options -funroll-loops -fno-math-errno)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  list(APPEND panoloc_matcher_options -fno-tree-loop-distribute-patterns)
endif()
set_source_files_properties(dp_matcher.cc PROPERTIES COMPILE_OPTIONS "${panoloc_matcher_options}")
