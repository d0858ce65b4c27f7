#ifndef PANOLOC_SERVER_GRPC_SERVER_H_
#define PANOLOC_SERVER_GRPC_SERVER_H_

#include <memory>
#include <optional>
#include <string>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/auth.h"
#include "server/backend.h"
#include "server/batch_runner.h"
#include "server/batch_service.h"
#include "server/executor.h"
#include "server/services.h"

namespace panoloc::server {

struct GrpcServerOptions {
  // host:port to listen on; port 0 picks a free port (see GrpcServer::port()).
  std::string listen_address = "127.0.0.1:50051";
  // Without TLS the server refuses to listen beyond loopback unless this is set.
  bool allow_insecure_remote = false;
  // Worker threads for request work (SQLite, relocalization), >= 1.
  int num_workers = 4;
  // How long Shutdown lets in-flight calls finish before cancelling them, >= 0.
  absl::Duration shutdown_grace = absl::Seconds(2);
  // TLS: PEM files of the server certificate (chain) and its private key; both or neither.
  std::string tls_cert_file;
  std::string tls_key_file;
  // TLS: PEM file of the CA that signs client certificates; when set, clients must present one.
  std::string tls_client_ca_file;
  // Bearer tokens with roles (server/auth.h); empty: no authorization.
  std::string token_file;
};

// True when every address `host` stands for is loopback (127.0.0.0/8, ::1, ::ffff:127.0.0.0/104):
// an IP literal (with or without brackets) as it is, a name as the resolver answers (all of its
// addresses, e.g. "localhost" from /etc/hosts). False for a name that does not resolve.
bool IsLoopbackHost(const std::string& host);
// Splits host:port (IPv6 in brackets) and checks the policy above (TLS counts as allowing
// remote): the address to bind, which without remote access is the first loopback address the
// host resolved to ("127.0.0.1:50051" for "localhost:50051"), so that gRPC's own lookup cannot
// answer differently; the address unchanged with remote access. InvalidArgument naming
// "listen" otherwise.
absl::StatusOr<std::string> ResolveListenAddress(const std::string& address,
                                                 bool allow_insecure_remote);
absl::Status ValidateListenAddress(const std::string& address, bool allow_insecure_remote);

// The panoloc gRPC server: LocalizationService, MapService, ScannerService, BatchService, the standard
// grpc.health.v1 health service and server reflection, on the callback API; optionally TLS
// (with optional client certificates) and bearer-token authorization. Does not own the
// backend, which must outlive it.
class GrpcServer {
 public:
  // With a `batch` runner the BatchService is served too (else it is UNIMPLEMENTED). Neither
  // the backend nor the runner is owned; both must outlive the server.
  static absl::StatusOr<std::unique_ptr<GrpcServer>> Start(const GrpcServerOptions& options,
                                                           Backend* backend,
                                                           BatchRunner* batch = nullptr);
  ~GrpcServer();

  int port() const { return port_; }
  // Closes the backend's fan-outs (streams finish after their queued writes), lets in-flight
  // calls finish within the grace period, then stops the workers. Idempotent; thread-safe.
  void Shutdown();
  // Blocks until Shutdown finished.
  void Wait();

 private:
  GrpcServer(const GrpcServerOptions& options, Backend* backend, BatchRunner* batch,
             std::optional<Authorizer> auth);

  const GrpcServerOptions options_;
  Backend* const backend_;
  std::optional<Authorizer> auth_;
  Executor executor_;
  LocalizationService localization_;
  MapService maps_;
  ScannerService scanner_;
  std::optional<BatchService> batch_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  absl::Mutex mu_;
  bool shut_down_ ABSL_GUARDED_BY(mu_) = false;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_GRPC_SERVER_H_
