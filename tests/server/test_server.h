#ifndef PANOLOC_TESTS_SERVER_TEST_SERVER_H_
#define PANOLOC_TESTS_SERVER_TEST_SERVER_H_

#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "server/grpc_server.h"

namespace panoloc::server {

// A GrpcServer on 127.0.0.1 with a port picked by the system (with the BatchService when given
// a runner), and a client connected to it.
struct TestServer {
  std::unique_ptr<GrpcServer> server;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<client::Client> client;

  explicit TestServer(Backend* backend, GrpcServerOptions options = {},
                      client::ClientOptions client_options = {}, BatchRunner* batch = nullptr) {
    options.listen_address = "127.0.0.1:0";
    options.num_workers = 2;
    options.shutdown_grace = absl::Seconds(1);
    absl::StatusOr<std::unique_ptr<GrpcServer>> started = GrpcServer::Start(options, backend, batch);
    EXPECT_TRUE(started.ok()) << started.status();
    if (!started.ok()) return;
    server = std::move(*started);
    const std::string address = absl::StrCat("127.0.0.1:", server->port());
    channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
    client_options.deadline = absl::Seconds(10);
    absl::StatusOr<std::unique_ptr<client::Client>> made =
        client::Client::Create(address, client_options);
    EXPECT_TRUE(made.ok()) << made.status();
    if (made.ok()) client = std::move(*made);
  }
  ~TestServer() {
    if (server != nullptr) server->Shutdown();
  }
};

}  // namespace panoloc::server

#endif  // PANOLOC_TESTS_SERVER_TEST_SERVER_H_
