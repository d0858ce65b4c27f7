# panoloc::proto: the generated C++ of proto/panoloc/v1/*.proto (messages and gRPC stubs).
# Generated code is compiled without our -Werror flags.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

set(PANOLOC_PROTOS types localization map scanner batch)
set(PANOLOC_PROTO_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${PANOLOC_PROTO_GEN_DIR}/panoloc/v1)

set(PANOLOC_PROTO_SRCS)
foreach(name IN LISTS PANOLOC_PROTOS)
  set(proto ${CMAKE_CURRENT_SOURCE_DIR}/panoloc/v1/${name}.proto)
  set(out ${PANOLOC_PROTO_GEN_DIR}/panoloc/v1/${name})
  add_custom_command(
    OUTPUT ${out}.pb.cc ${out}.pb.h ${out}.grpc.pb.cc ${out}.grpc.pb.h
    COMMAND protobuf::protoc
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
      --cpp_out=${PANOLOC_PROTO_GEN_DIR}
      --grpc_out=${PANOLOC_PROTO_GEN_DIR}
      --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
      ${proto}
    DEPENDS ${proto}
    COMMENT "protoc ${name}.proto"
    VERBATIM)
  list(APPEND PANOLOC_PROTO_SRCS ${out}.pb.cc ${out}.grpc.pb.cc)
endforeach()

add_library(panoloc_proto ${PANOLOC_PROTO_SRCS})
add_library(panoloc::proto ALIAS panoloc_proto)
target_include_directories(panoloc_proto SYSTEM PUBLIC ${PANOLOC_PROTO_GEN_DIR})
target_link_libraries(panoloc_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
