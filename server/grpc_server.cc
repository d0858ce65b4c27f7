#include "server/grpc_server.h"

#include <chrono>
#include <fstream>
#include <sstream>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace panoloc::server {

bool IsLoopbackHost(const std::string& host) {
  std::string h = host;
  if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  return h == "localhost" || h == "::1" || absl::StartsWith(h, "127.");
}

absl::Status ValidateListenAddress(const std::string& address, bool allow_insecure_remote) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0) {
    return absl::InvalidArgumentError(absl::StrCat("listen: '", address, "' is not host:port"));
  }
  const std::string host = address.substr(0, colon);
  int port = 0;
  if (!absl::SimpleAtoi(address.substr(colon + 1), &port) || port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("listen: bad port in '", address, "'"));
  }
  if (!IsLoopbackHost(host) && !allow_insecure_remote) {
    return absl::InvalidArgumentError(absl::StrCat(
        "listen: '", host,
        "' is not a loopback address; without TLS the server only listens on loopback "
        "(pass --allow_insecure_remote to override)"));
  }
  return absl::OkStatus();
}

namespace {

absl::StatusOr<std::string> ReadPem(const std::string& path, const std::string& field) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat(field, ": cannot read ", path));
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeCredentials(
    const GrpcServerOptions& options) {
  if (options.tls_cert_file.empty() != options.tls_key_file.empty()) {
    return absl::InvalidArgumentError("tls_cert_file, tls_key_file: give both or neither");
  }
  if (options.tls_cert_file.empty()) {
    if (!options.tls_client_ca_file.empty()) {
      return absl::InvalidArgumentError("tls_client_ca_file: needs tls_cert_file and tls_key_file");
    }
    return grpc::InsecureServerCredentials();
  }
  absl::StatusOr<std::string> cert = ReadPem(options.tls_cert_file, "tls_cert_file");
  if (!cert.ok()) return cert.status();
  absl::StatusOr<std::string> key = ReadPem(options.tls_key_file, "tls_key_file");
  if (!key.ok()) return key.status();
  grpc::SslServerCredentialsOptions ssl;
  ssl.pem_key_cert_pairs.push_back({*key, *cert});
  if (!options.tls_client_ca_file.empty()) {
    absl::StatusOr<std::string> ca = ReadPem(options.tls_client_ca_file, "tls_client_ca_file");
    if (!ca.ok()) return ca.status();
    ssl.pem_root_certs = *ca;
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(ssl);
}

}  // namespace

GrpcServer::GrpcServer(const GrpcServerOptions& options, Backend* backend, BatchRunner* batch,
                       std::optional<Authorizer> auth)
    : options_(options),
      backend_(backend),
      auth_(std::move(auth)),
      executor_(options.num_workers),
      localization_(backend, &executor_, auth_.has_value() ? &*auth_ : nullptr),
      maps_(backend, &executor_, auth_.has_value() ? &*auth_ : nullptr),
      scanner_(backend, &executor_, auth_.has_value() ? &*auth_ : nullptr) {
  if (batch != nullptr) batch_.emplace(batch, &executor_, auth_.has_value() ? &*auth_ : nullptr);
}

absl::StatusOr<std::unique_ptr<GrpcServer>> GrpcServer::Start(const GrpcServerOptions& options,
                                                              Backend* backend,
                                                              BatchRunner* batch) {
  const bool tls = !options.tls_cert_file.empty();
  if (absl::Status s =
          ValidateListenAddress(options.listen_address, options.allow_insecure_remote || tls);
      !s.ok()) {
    return s;
  }
  if (options.num_workers < 1) return absl::InvalidArgumentError("num_workers: must be >= 1");
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials = MakeCredentials(options);
  if (!credentials.ok()) return credentials.status();
  std::optional<Authorizer> auth;
  if (!options.token_file.empty()) {
    absl::StatusOr<Authorizer> read = Authorizer::ReadFile(options.token_file);
    if (!read.ok()) return read.status();
    auth = std::move(*read);
  }
  std::unique_ptr<GrpcServer> server(new GrpcServer(options, backend, batch, std::move(auth)));
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen_address, *credentials, &server->port_);
  builder.RegisterService(&server->localization_);
  builder.RegisterService(&server->maps_);
  builder.RegisterService(&server->scanner_);
  if (server->batch_.has_value()) builder.RegisterService(&*server->batch_);
  server->server_ = builder.BuildAndStart();
  if (server->server_ == nullptr || server->port_ == 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on ", options.listen_address, " (in use?)"));
  }
  if (grpc::HealthCheckServiceInterface* health = server->server_->GetHealthCheckService()) {
    health->SetServingStatus(true);
  }
  return server;
}

GrpcServer::~GrpcServer() { Shutdown(); }

void GrpcServer::Shutdown() {
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_) return;
    shut_down_ = true;
  }
  if (server_ != nullptr) {
    if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
      health->SetServingStatus(false);
    }
  }
  backend_->poses().Close();
  backend_->scans().Close();
  if (server_ != nullptr) {
    const auto deadline =
        std::chrono::system_clock::now() +
        std::chrono::milliseconds(absl::ToInt64Milliseconds(options_.shutdown_grace));
    server_->Shutdown(deadline);
  }
  executor_.Shutdown();
  if (server_ != nullptr) server_->Wait();
}

void GrpcServer::Wait() {
  if (server_ != nullptr) server_->Wait();
}

}  // namespace panoloc::server
