# panoloc::client: the C++ client library on the generated API; the `panoloc` command line.
find_package(gRPC CONFIG REQUIRED)

add_library(panoloc_client
  client.cc
  map_svg.cc
  output.cc
)
add_library(panoloc::client ALIAS panoloc_client)
target_include_directories(panoloc_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(panoloc_client PUBLIC panoloc::proto gRPC::grpc++ absl::status
  absl::statusor absl::time absl::strings absl::str_format)
panoloc_set_warnings(panoloc_client)

# The CLI reads CARMEN logs (relocalize) through hw; the library itself knows only the API.
add_executable(panoloc panoloc_main.cc)
target_link_libraries(panoloc PRIVATE panoloc::client panoloc::hw absl::flags absl::flags_parse
  absl::flags_usage)
panoloc_set_warnings(panoloc)
