#ifndef PANOLOC_CLIENT_CLIENT_H_
#define PANOLOC_CLIENT_CLIENT_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "panoloc/v1/batch.grpc.pb.h"
#include "panoloc/v1/localization.grpc.pb.h"
#include "panoloc/v1/map.grpc.pb.h"
#include "panoloc/v1/scanner.grpc.pb.h"

namespace panoloc::client {

struct ClientOptions {
  // Deadline of every unary call, > 0.
  absl::Duration deadline = absl::Seconds(10);
  // Sent as "authorization: Bearer TOKEN" with every call; empty: none.
  std::string token;
  // TLS: PEM file of the CA that signed the server certificate; empty: plaintext.
  std::string tls_ca_file;
  // TLS client certificate and key (PEM files), for servers that require one.
  std::string tls_cert_file;
  std::string tls_key_file;
};

// gRPC status -> absl::Status, same code and message.
absl::Status FromGrpcStatus(const grpc::Status& status);

// An exported map: the blob of ExportMap in its format version.
struct ExportedMap {
  uint32_t format_version = 0;
  std::string map_name;
  std::string data;
};

// Replies up to this size are accepted (gRPC's default is 4 MB): ListNodes with include_scans
// returns every node's scans at once (a few MB for a building of a few hundred nodes).
inline constexpr int kMaxReceiveMessageBytes = 512 * 1024 * 1024;

// A C++ client of the panoloc API. Every call carries a deadline (ClientOptions::deadline for
// unary calls, the given duration for streams) and returns the server's status as absl::Status.
// Thread-safe (calls may be made concurrently).
class Client {
 public:
  // The channel connects lazily; InvalidArgument for an empty address or a bad deadline,
  // NotFound for unreadable TLS files.
  static absl::StatusOr<std::unique_ptr<Client>> Create(const std::string& address,
                                                        const ClientOptions& options = {});
  // Over an existing channel (tests, custom credentials).
  Client(std::shared_ptr<grpc::Channel> channel, const ClientOptions& options);

  // --- LocalizationService ---
  absl::StatusOr<panoloc::v1::GetStatusResponse> GetStatus();
  absl::StatusOr<panoloc::v1::RelocalizeResponse> Relocalize(
      const panoloc::v1::RelocalizeRequest& request);
  absl::StatusOr<panoloc::v1::SetModeResponse> SetMode(panoloc::v1::Mode mode,
                                                       const std::string& map_name);
  // Streams poses for at most `duration` (the stream's deadline) or until `on_pose` returns
  // false. OK when stopped by `on_pose`, by the duration or by the server finishing the stream.
  absl::Status StreamPoses(absl::Duration duration, int queue_size,
                           const std::function<bool(const panoloc::v1::PoseUpdate&)>& on_pose);

  // --- MapService ---
  absl::StatusOr<std::vector<panoloc::v1::MapInfo>> ListMaps();
  absl::StatusOr<panoloc::v1::MapInfo> CreateMap(const std::string& name);
  absl::Status DeleteMap(const std::string& name);
  absl::StatusOr<panoloc::v1::MapInfo> GetMap(const std::string& name);
  absl::StatusOr<std::vector<panoloc::v1::Node>> ListNodes(
      const panoloc::v1::ListNodesRequest& request);
  absl::StatusOr<panoloc::v1::Node> GetNode(const std::string& map_name, int64_t node,
                                            bool include_scan);
  absl::StatusOr<std::vector<panoloc::v1::Edge>> ListEdges(const std::string& map_name,
                                                           int64_t node);
  absl::StatusOr<panoloc::v1::Route> FindRoute(const std::string& map_name, int64_t from,
                                               int64_t to, bool allow_reverse);
  absl::StatusOr<ExportedMap> ExportMap(const std::string& name);
  absl::StatusOr<panoloc::v1::MapInfo> ImportMap(const std::string& name,
                                                 const ExportedMap& map);
  // Loop closure and pose-graph optimisation of a stored map on the server, with `deadline`
  // (seconds to minutes: longer than a query's).
  absl::StatusOr<panoloc::v1::OptimizeMapResponse> OptimizeMap(const std::string& name,
                                                               absl::Duration deadline);

  // --- ScannerService ---
  absl::StatusOr<panoloc::v1::ScannerInfo> GetScannerInfo();
  absl::StatusOr<panoloc::v1::ScannerInfo> Configure(const panoloc::v1::ConfigureRequest& request);
  // Like StreamPoses.
  absl::Status StreamScans(const panoloc::v1::StreamScansRequest& request,
                           absl::Duration duration,
                           const std::function<bool(const panoloc::v1::ScanUpdate&)>& on_scan);

  // --- BatchService ---
  // Uploads the bytes of a CARMEN log (plain or gzip) in chunks as a new job; `on_progress` (may
  // be empty) gets the bytes sent so far. The upload has `duration` as its deadline.
  absl::StatusOr<panoloc::v1::Job> SubmitLog(
      const panoloc::v1::JobHeader& header, const std::string& log_bytes, absl::Duration duration,
      const std::function<void(size_t sent, size_t total)>& on_progress = {});
  // Uploads scans as a new job.
  absl::StatusOr<panoloc::v1::Job> SubmitScans(const panoloc::v1::JobHeader& header,
                                               const std::vector<panoloc::v1::Scan>& scans,
                                               absl::Duration duration);
  absl::StatusOr<panoloc::v1::Job> GetJob(int64_t id);
  absl::StatusOr<std::vector<panoloc::v1::Job>> ListJobs();
  absl::StatusOr<panoloc::v1::Job> CancelJob(int64_t id);
  // The job's results in scan order from `from_sequence`, following a running job, for at most
  // `duration` or until `on_pose` returns false. OK when the job is done (and all its results
  // were delivered), when stopped by `on_pose` or by the duration; CANCELLED / ABORTED for a
  // cancelled / failed job.
  absl::Status StreamResults(int64_t id, int64_t from_sequence, absl::Duration duration,
                             const std::function<bool(const panoloc::v1::PoseUpdate&)>& on_pose);

 private:
  // Deadline `d` and the token.
  void Prepare(grpc::ClientContext& context, absl::Duration d) const;
  void Prepare(grpc::ClientContext& context) const { Prepare(context, options_.deadline); }

  const ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<panoloc::v1::LocalizationService::Stub> localization_;
  std::unique_ptr<panoloc::v1::MapService::Stub> maps_;
  std::unique_ptr<panoloc::v1::ScannerService::Stub> scanner_;
  std::unique_ptr<panoloc::v1::BatchService::Stub> batch_;
};

}  // namespace panoloc::client

#endif  // PANOLOC_CLIENT_CLIENT_H_
