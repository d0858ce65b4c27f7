// Bearer-token roles and TLS over a real loopback channel, against the real backend without a
// scanner.

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "server/auth.h"
#include "server/batch_runner.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;

constexpr char kReadToken[] = "read-token-0123456789";
constexpr char kWriteToken[] = "write-token-0123456789";

std::string WriteTemp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "/panoloc_security_" + name;
  std::ofstream(path) << text;
  return path;
}

std::unique_ptr<CoreBackend> MakeBackend(const std::string& name) {
  const std::string db = ::testing::TempDir() + "/panoloc_security_" + name + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db + suffix).c_str());
  CoreBackendOptions options;
  options.db_path = db;
  absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
  EXPECT_TRUE(backend.ok()) << backend.status();
  if (!backend.ok()) return nullptr;
  EXPECT_TRUE((*backend)->Start().ok());
  return std::move(*backend);
}

GrpcServerOptions WithTokens() {
  GrpcServerOptions options;
  // One file per test, so that tests run in parallel processes do not share it.
  options.token_file = WriteTemp(
      absl::StrCat(::testing::UnitTest::GetInstance()->current_test_info()->name(), ".tokens"), absl::StrCat("# role per token\n", kReadToken, " read-only\n", kWriteToken,
                             " read-write\n"));
  return options;
}

client::ClientOptions WithToken(const std::string& token) {
  client::ClientOptions options;
  options.token = token;
  return options;
}

TEST(AuthorizerTest, ParsesRolesAndRefusesMalformedFiles) {
  absl::StatusOr<Authorizer> auth =
      Authorizer::Parse(absl::StrCat(kReadToken, " read-only\n\n# c\n", kWriteToken, " read-write"));
  ASSERT_TRUE(auth.ok()) << auth.status();
  EXPECT_EQ(auth->num_tokens(), 2);
  EXPECT_EQ(Authorizer::Parse("short read-only").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(Authorizer::Parse(absl::StrCat(kReadToken, " admin")).status().message()),
              ::testing::HasSubstr("line 1"));
  EXPECT_EQ(Authorizer::Parse("").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SecurityTest, CallsWithoutAKnownTokenAreUnauthenticated) {
  std::unique_ptr<CoreBackend> backend = MakeBackend("none");
  ASSERT_NE(backend, nullptr);
  TestServer anonymous(backend.get(), WithTokens());
  EXPECT_EQ(anonymous.client->ListMaps().status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(anonymous.client->GetStatus().status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(anonymous.client
                ->StreamPoses(absl::Seconds(5), 0, [](const v1::PoseUpdate&) { return true; })
                .code(),
            absl::StatusCode::kUnauthenticated);
  anonymous.server->Shutdown();
  std::unique_ptr<CoreBackend> backend2 = MakeBackend("wrong");
  TestServer wrong(backend2.get(), WithTokens(), WithToken("not-a-known-token-at-all"));
  EXPECT_EQ(wrong.client->ListMaps().status().code(), absl::StatusCode::kUnauthenticated);
}

TEST(SecurityTest, ReadOnlyTokenReadsButCannotWrite) {
  std::unique_ptr<CoreBackend> backend = MakeBackend("roles");
  ASSERT_NE(backend, nullptr);
  {
    TestServer writer(backend.get(), WithTokens(), WithToken(kWriteToken));
    ASSERT_TRUE(writer.client->CreateMap("lab").ok());
  }
  std::unique_ptr<CoreBackend> backend2 = MakeBackend("roles2");
  TestServer reader(backend2.get(), WithTokens(), WithToken(kReadToken));
  EXPECT_TRUE(reader.client->ListMaps().ok());
  EXPECT_TRUE(reader.client->GetStatus().ok());
  EXPECT_EQ(reader.client->CreateMap("x").status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(reader.client->DeleteMap("x").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(reader.client->SetMode(v1::MODE_CHAINED, "").status().code(),
            absl::StatusCode::kPermissionDenied);
  client::ExportedMap map;
  map.format_version = 1;
  EXPECT_EQ(reader.client->ImportMap("x", map).status().code(),
            absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(reader.client->Configure(v1::ConfigureRequest()).status().code(),
            absl::StatusCode::kPermissionDenied);
}

TEST(SecurityTest, BatchWritesNeedAReadWriteToken) {
  std::unique_ptr<CoreBackend> backend = MakeBackend("batch");
  ASSERT_NE(backend, nullptr);
  BatchRunnerOptions batch_options;
  batch_options.db_path = ::testing::TempDir() + "/panoloc_security_batch.db";
  absl::StatusOr<std::unique_ptr<BatchRunner>> runner = BatchRunner::Create(batch_options);
  ASSERT_TRUE(runner.ok()) << runner.status();
  (*runner)->Start();
  std::ifstream in(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz",
                   std::ios::binary);
  const std::string log((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  v1::JobHeader header;
  header.set_mode(v1::MODE_CHAINED);
  int64_t id = -1;
  {
    TestServer writer(backend.get(), WithTokens(), WithToken(kWriteToken), runner->get());
    absl::StatusOr<v1::Job> job = writer.client->SubmitLog(header, log, absl::Seconds(30));
    ASSERT_TRUE(job.ok()) << job.status();
    id = job->id();
  }
  TestServer reader(backend.get(), WithTokens(), WithToken(kReadToken), runner->get());
  EXPECT_EQ(reader.client->SubmitLog(header, log, absl::Seconds(30)).status().code(),
            absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(reader.client->CancelJob(id).status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_TRUE(reader.client->GetJob(id).ok());
  EXPECT_TRUE(reader.client->ListJobs().ok());
  EXPECT_TRUE(reader.client
                  ->StreamResults(id, 0, absl::Seconds(60),
                                  [](const v1::PoseUpdate&) { return true; })
                  .ok());
  TestServer anonymous(backend.get(), WithTokens(), {}, runner->get());
  EXPECT_EQ(anonymous.client->ListJobs().status().code(), absl::StatusCode::kUnauthenticated);
  (*runner)->Stop();
}

TEST(SecurityTest, TlsServerTalksToATrustingClientOnly) {
  const std::string dir = ::testing::TempDir();
  const std::string key = dir + "/panoloc_security_tls_key.pem";
  const std::string cert = dir + "/panoloc_security_tls_cert.pem";
  const std::string command = absl::StrCat(
      "openssl req -x509 -newkey rsa:2048 -nodes -keyout ", key, " -out ", cert,
      " -days 1 -subj /CN=localhost -addext subjectAltName=IP:127.0.0.1,DNS:localhost"
      " > /dev/null 2>&1");
  if (std::system(command.c_str()) != 0) GTEST_SKIP() << "openssl is not available";
  std::unique_ptr<CoreBackend> backend = MakeBackend("tls");
  ASSERT_NE(backend, nullptr);
  GrpcServerOptions options;
  options.tls_cert_file = cert;
  options.tls_key_file = key;
  client::ClientOptions trusting;
  trusting.tls_ca_file = cert;
  TestServer server(backend.get(), options, trusting);
  ASSERT_NE(server.client, nullptr);
  absl::StatusOr<std::vector<v1::MapInfo>> maps = server.client->ListMaps();
  EXPECT_TRUE(maps.ok()) << maps.status();
  // A plaintext client cannot talk to it.
  client::ClientOptions plain;
  plain.deadline = absl::Seconds(2);
  client::Client plaintext(server.channel, plain);
  EXPECT_FALSE(plaintext.ListMaps().ok());
}

TEST(SecurityTest, TlsOptionsAreValidated) {
  std::unique_ptr<CoreBackend> backend = MakeBackend("tlsopt");
  ASSERT_NE(backend, nullptr);
  GrpcServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.tls_cert_file = "/nonexistent/cert.pem";
  EXPECT_EQ(GrpcServer::Start(options, backend.get()).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.tls_key_file = "/nonexistent/key.pem";
  EXPECT_EQ(GrpcServer::Start(options, backend.get()).status().code(),
            absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace panoloc::server
