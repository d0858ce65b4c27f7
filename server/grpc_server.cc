#include "server/grpc_server.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <vector>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace panoloc::server {

namespace {

std::string Unbracketed(const std::string& host) {
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    return host.substr(1, host.size() - 2);
  }
  return host;
}

bool IsLoopback(const sockaddr* address) {
  if (address->sa_family == AF_INET) {
    const auto* v4 = reinterpret_cast<const sockaddr_in*>(address);
    return (ntohl(v4->sin_addr.s_addr) >> 24) == 127;
  }
  if (address->sa_family == AF_INET6) {
    const in6_addr& v6 = reinterpret_cast<const sockaddr_in6*>(address)->sin6_addr;
    if (IN6_IS_ADDR_LOOPBACK(&v6)) return true;
    return IN6_IS_ADDR_V4MAPPED(&v6) && v6.s6_addr[12] == 127;  // ::ffff:127.x.y.z
  }
  return false;
}

std::string NumericHost(const sockaddr* address) {
  char text[INET6_ADDRSTRLEN] = {};
  if (address->sa_family == AF_INET) {
    inet_ntop(AF_INET, &reinterpret_cast<const sockaddr_in*>(address)->sin_addr, text,
              sizeof(text));
    return text;
  }
  inet_ntop(AF_INET6, &reinterpret_cast<const sockaddr_in6*>(address)->sin6_addr, text,
            sizeof(text));
  return absl::StrCat("[", text, "]");
}

// The loopback addresses among those `host` stands for (itself when it is an IP literal,
// getaddrinfo does no lookup then; else what the resolver gives), numeric, IPv6 in brackets;
// *all_loopback says whether there were others. NotFound when it does not resolve.
absl::StatusOr<std::vector<std::string>> LoopbackAddressesOf(const std::string& host,
                                                             bool* all_loopback) {
  addrinfo hints = {};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const int error = getaddrinfo(Unbracketed(host).c_str(), nullptr, &hints, &found);
  if (error != 0 || found == nullptr) {
    return absl::NotFoundError(absl::StrCat("does not resolve (", gai_strerror(error), ")"));
  }
  std::vector<std::string> loopback;
  *all_loopback = true;
  for (const addrinfo* a = found; a != nullptr; a = a->ai_next) {
    if (IsLoopback(a->ai_addr)) {
      loopback.push_back(NumericHost(a->ai_addr));
    } else {
      *all_loopback = false;
    }
  }
  freeaddrinfo(found);
  return loopback;
}

}  // namespace

bool IsLoopbackHost(const std::string& host) {
  bool all_loopback = false;
  absl::StatusOr<std::vector<std::string>> addresses = LoopbackAddressesOf(host, &all_loopback);
  return addresses.ok() && all_loopback && !addresses->empty();
}

absl::StatusOr<std::string> ResolveListenAddress(const std::string& address,
                                                 bool allow_insecure_remote) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0) {
    return absl::InvalidArgumentError(absl::StrCat("listen: '", address, "' is not host:port"));
  }
  const std::string host = address.substr(0, colon);
  const std::string port_text = address.substr(colon + 1);
  int port = 0;
  if (!absl::SimpleAtoi(port_text, &port) || port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("listen: bad port in '", address, "'"));
  }
  if (allow_insecure_remote) return address;
  // Issue 18, item 7h: a prefix test let "127.evil.example" through. Every address the name
  // resolves to must be loopback, and the server binds the first of them, not the name, so that
  // a second lookup cannot answer differently.
  bool all_loopback = false;
  absl::StatusOr<std::vector<std::string>> loopback = LoopbackAddressesOf(host, &all_loopback);
  if (!loopback.ok() || !all_loopback || loopback->empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "listen: '", host, "' ",
        loopback.ok() ? "resolves to an address that is not loopback"
                      : std::string(loopback.status().message()),
        "; without TLS the server only listens on loopback (pass --allow_insecure_remote to "
        "override)"));
  }
  return absl::StrCat(loopback->front(), ":", port_text);
}

absl::Status ValidateListenAddress(const std::string& address, bool allow_insecure_remote) {
  return ResolveListenAddress(address, allow_insecure_remote).status();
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
  absl::StatusOr<std::string> listen_address =
      ResolveListenAddress(options.listen_address, options.allow_insecure_remote || tls);
  if (!listen_address.ok()) return listen_address.status();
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
  builder.AddListeningPort(*listen_address, *credentials, &server->port_);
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
