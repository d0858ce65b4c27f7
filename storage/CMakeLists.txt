add_library(panoloc_storage
  job_store.cc
  map_store.cc
  schema.cc
  scan_codec.cc
  sqlite.cc
)
add_library(panoloc::storage ALIAS panoloc_storage)
target_link_libraries(panoloc_storage PUBLIC panoloc::core SQLite::SQLite3 absl::status
  absl::statusor absl::strings)
panoloc_set_warnings(panoloc_storage)
