#ifndef PANOLOC_SERVER_SERVICES_H_
#define PANOLOC_SERVER_SERVICES_H_

#include <grpcpp/grpcpp.h>

#include "panoloc/v1/localization.grpc.pb.h"
#include "panoloc/v1/map.grpc.pb.h"
#include "panoloc/v1/scanner.grpc.pb.h"
#include "server/auth.h"
#include "server/backend.h"
#include "server/executor.h"

// The gRPC services on the callback API. Every handler validates its request (InvalidArgument
// naming the field), hands the work to the executor (never blocking a reaction), calls the
// Backend there, converts the result and finishes the reactor from the worker. Streams are
// ServerWriteReactors with at most one write in flight. The services do not own the backend or
// the executor, which must outlive the grpc::Server. With an Authorizer, every call needs a
// bearer token; writes (maps, mode, scanner configuration) need a read-write one.

namespace panoloc::server {

// Limits of requests, so that nothing a client sends can exhaust the server.
inline constexpr int kMaxNameLength = 128;
inline constexpr int kMaxPoseQueue = 1024;
inline constexpr int kDefaultPoseQueue = 16;
inline constexpr int kMaxHypotheses = 100;
inline constexpr size_t kMapChunkBytes = 64 * 1024;
inline constexpr size_t kMaxImportBytes = 256 * 1024 * 1024;

// A map name: 1 to kMaxNameLength printable characters. InvalidArgument naming `field`.
absl::Status ValidateMapName(const std::string& name, const std::string& field);

class LocalizationService final : public panoloc::v1::LocalizationService::CallbackService {
 public:
  LocalizationService(Backend* backend, Executor* executor, const Authorizer* auth = nullptr)
      : backend_(backend), executor_(executor), auth_(auth) {}

  grpc::ServerWriteReactor<panoloc::v1::PoseUpdate>* StreamPoses(
      grpc::CallbackServerContext* context,
      const panoloc::v1::StreamPosesRequest* request) override;
  grpc::ServerUnaryReactor* Relocalize(grpc::CallbackServerContext* context,
                                       const panoloc::v1::RelocalizeRequest* request,
                                       panoloc::v1::RelocalizeResponse* response) override;
  grpc::ServerUnaryReactor* SetMode(grpc::CallbackServerContext* context,
                                    const panoloc::v1::SetModeRequest* request,
                                    panoloc::v1::SetModeResponse* response) override;
  grpc::ServerUnaryReactor* GetStatus(grpc::CallbackServerContext* context,
                                      const panoloc::v1::GetStatusRequest* request,
                                      panoloc::v1::GetStatusResponse* response) override;

 private:
  Backend* const backend_;
  Executor* const executor_;
  const Authorizer* const auth_;  // null: no authorization
};

class MapService final : public panoloc::v1::MapService::CallbackService {
 public:
  MapService(Backend* backend, Executor* executor, const Authorizer* auth = nullptr)
      : backend_(backend), executor_(executor), auth_(auth) {}

  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* context,
                                     const panoloc::v1::ListMapsRequest* request,
                                     panoloc::v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* context,
                                      const panoloc::v1::CreateMapRequest* request,
                                      panoloc::v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* context,
                                      const panoloc::v1::DeleteMapRequest* request,
                                      panoloc::v1::DeleteMapResponse* response) override;
  grpc::ServerUnaryReactor* GetMap(grpc::CallbackServerContext* context,
                                   const panoloc::v1::GetMapRequest* request,
                                   panoloc::v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListNodes(grpc::CallbackServerContext* context,
                                      const panoloc::v1::ListNodesRequest* request,
                                      panoloc::v1::ListNodesResponse* response) override;
  grpc::ServerUnaryReactor* GetNode(grpc::CallbackServerContext* context,
                                    const panoloc::v1::GetNodeRequest* request,
                                    panoloc::v1::Node* response) override;
  grpc::ServerUnaryReactor* ListEdges(grpc::CallbackServerContext* context,
                                      const panoloc::v1::ListEdgesRequest* request,
                                      panoloc::v1::ListEdgesResponse* response) override;
  grpc::ServerUnaryReactor* FindRoute(grpc::CallbackServerContext* context,
                                      const panoloc::v1::FindRouteRequest* request,
                                      panoloc::v1::Route* response) override;
  grpc::ServerWriteReactor<panoloc::v1::MapChunk>* ExportMap(
      grpc::CallbackServerContext* context,
      const panoloc::v1::ExportMapRequest* request) override;
  grpc::ServerReadReactor<panoloc::v1::MapChunk>* ImportMap(
      grpc::CallbackServerContext* context, panoloc::v1::MapInfo* response) override;
  // Runs on the executor like every heavy call (seconds on a map of a few hundred nodes); the
  // call's deadline is handed to the backend, which stores nothing once it has passed.
  grpc::ServerUnaryReactor* OptimizeMap(grpc::CallbackServerContext* context,
                                        const panoloc::v1::OptimizeMapRequest* request,
                                        panoloc::v1::OptimizeMapResponse* response) override;

 private:
  Backend* const backend_;
  Executor* const executor_;
  const Authorizer* const auth_;  // null: no authorization
};

class ScannerService final : public panoloc::v1::ScannerService::CallbackService {
 public:
  ScannerService(Backend* backend, Executor* executor, const Authorizer* auth = nullptr)
      : backend_(backend), executor_(executor), auth_(auth) {}

  grpc::ServerUnaryReactor* GetScannerInfo(grpc::CallbackServerContext* context,
                                           const panoloc::v1::GetScannerInfoRequest* request,
                                           panoloc::v1::ScannerInfo* response) override;
  grpc::ServerUnaryReactor* Configure(grpc::CallbackServerContext* context,
                                      const panoloc::v1::ConfigureRequest* request,
                                      panoloc::v1::ScannerInfo* response) override;
  grpc::ServerWriteReactor<panoloc::v1::ScanUpdate>* StreamScans(
      grpc::CallbackServerContext* context,
      const panoloc::v1::StreamScansRequest* request) override;

 private:
  Backend* const backend_;
  Executor* const executor_;
  const Authorizer* const auth_;  // null: no authorization
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_SERVICES_H_
