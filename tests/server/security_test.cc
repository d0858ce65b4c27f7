// Bearer-token roles and TLS over a real loopback channel, against the real backend without a
// scanner.

#include <sys/stat.h>
#include <unistd.h>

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

// Written for the owner only (a token file that others may read is refused).
std::string WriteTemp(const std::string& name, const std::string& text, mode_t mode = 0600) {
  const std::string path = ::testing::TempDir() + "/panoloc_security_" + name;
  std::remove(path.c_str());
  std::ofstream(path) << text;
  EXPECT_EQ(chmod(path.c_str(), mode), 0);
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

// Issue 18, item 7h: a token file that others could read, or a symbolic link in its place, was
// accepted silently. Refused now, as ssh refuses such a private key.
TEST(AuthorizerTest, RefusesTokenFilesOthersMayReadOrThatAreLinks) {
  const std::string text = absl::StrCat(kReadToken, " read-only\n");
  absl::StatusOr<Authorizer> own = Authorizer::ReadFile(WriteTemp("own.tokens", text, 0600));
  ASSERT_TRUE(own.ok()) << own.status();
  EXPECT_EQ(own->num_tokens(), 1);
  EXPECT_TRUE(Authorizer::ReadFile(WriteTemp("own_ro.tokens", text, 0400)).ok());
  for (const mode_t mode : {0644, 0640, 0604, 0620, 0602, 0660}) {
    const std::string path = WriteTemp(absl::StrCat("open", mode, ".tokens"), text, mode);
    const absl::Status status = Authorizer::ReadFile(path).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition) << mode;
    EXPECT_THAT(std::string(status.message()), ::testing::HasSubstr("too open")) << status;
    EXPECT_THAT(std::string(status.message()), ::testing::HasSubstr("chmod 600")) << status;
  }
  // A link to a good file is refused too: whoever can change the link chooses the tokens.
  const std::string target = WriteTemp("target.tokens", text, 0600);
  const std::string link = ::testing::TempDir() + "/panoloc_security_link.tokens";
  std::remove(link.c_str());
  ASSERT_EQ(symlink(target.c_str(), link.c_str()), 0);
  const absl::Status linked = Authorizer::ReadFile(link).status();
  EXPECT_EQ(linked.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(linked.message()), ::testing::HasSubstr("symbolic link"));
  // A directory is not a token file; a missing file is NotFound.
  EXPECT_EQ(Authorizer::ReadFile(::testing::TempDir()).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(Authorizer::ReadFile(::testing::TempDir() + "/panoloc_no_such.tokens").status().code(),
            absl::StatusCode::kNotFound);
  // The server does not start with such a file.
  std::unique_ptr<CoreBackend> backend = MakeBackend("open_tokens");
  ASSERT_NE(backend, nullptr);
  GrpcServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.token_file = WriteTemp("server_open.tokens", text, 0644);
  EXPECT_EQ(GrpcServer::Start(options, backend.get()).status().code(),
            absl::StatusCode::kFailedPrecondition);
  options.token_file = link;
  EXPECT_EQ(GrpcServer::Start(options, backend.get()).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

// Issue 18, item 7h: "127.evil.example" passed the loopback check (a prefix test on the name).
// The host's resolved addresses must all be loopback, and the server binds the address checked.
TEST(ListenAddressTest, TheResolvedAddressesMustBeLoopback) {
  EXPECT_FALSE(IsLoopbackHost("127.evil.example"));
  EXPECT_FALSE(IsLoopbackHost("127.0.0.1.nip.invalid"));
  EXPECT_FALSE(IsLoopbackHost("0.0.0.0"));
  EXPECT_FALSE(IsLoopbackHost("[::]"));
  EXPECT_FALSE(IsLoopbackHost("10.0.0.1"));
  EXPECT_TRUE(IsLoopbackHost("127.0.0.1"));
  EXPECT_TRUE(IsLoopbackHost("127.255.0.9"));
  EXPECT_TRUE(IsLoopbackHost("[::1]"));
  EXPECT_TRUE(IsLoopbackHost("::ffff:127.0.0.1"));
  EXPECT_FALSE(IsLoopbackHost("::ffff:10.0.0.1"));
  const absl::Status evil = ValidateListenAddress("127.evil.example:30012", false);
  EXPECT_EQ(evil.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(evil.message()), ::testing::HasSubstr("127.evil.example"));
  EXPECT_THAT(std::string(evil.message()), ::testing::HasSubstr("does not resolve"));
  // With remote access allowed the name is left to gRPC as before.
  absl::StatusOr<std::string> remote = ResolveListenAddress("127.evil.example:30012", true);
  ASSERT_TRUE(remote.ok());
  EXPECT_EQ(*remote, "127.evil.example:30012");
  // A name is bound as the loopback address it resolved to; a literal as it is.
  absl::StatusOr<std::string> local = ResolveListenAddress("localhost:0", false);
  ASSERT_TRUE(local.ok()) << local.status();
  EXPECT_TRUE(*local == "127.0.0.1:0" || *local == "[::1]:0") << *local;
  EXPECT_EQ(*ResolveListenAddress("127.0.0.1:50051", false), "127.0.0.1:50051");
  EXPECT_EQ(*ResolveListenAddress("[::1]:50051", false), "[::1]:50051");
  std::unique_ptr<CoreBackend> backend = MakeBackend("listen");
  ASSERT_NE(backend, nullptr);
  GrpcServerOptions options;
  options.listen_address = "127.evil.example:0";
  EXPECT_EQ(GrpcServer::Start(options, backend.get()).status().code(),
            absl::StatusCode::kInvalidArgument);
  options.listen_address = "localhost:0";
  absl::StatusOr<std::unique_ptr<GrpcServer>> started = GrpcServer::Start(options, backend.get());
  ASSERT_TRUE(started.ok()) << started.status();
  EXPECT_GT((*started)->port(), 0);
  (*started)->Shutdown();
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
