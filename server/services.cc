#include "server/services.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "server/conversions.h"
#include "server/service_util.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using internal::Authorize;
using internal::Defer;
using internal::FailedWriter;
using internal::Invalid;
using internal::Reject;

// A stream fed by a FanOut: at most one write in flight; the subscription's bounded queue keeps
// the newest items while a write is outstanding. Finishes OK when the fan-out closes (server
// shutdown, after the queued items were written) and CANCELLED when the client goes away.
template <typename Record, typename Message>
class FanOutWriter final : public grpc::ServerWriteReactor<Message> {
 public:
  using Convert = std::function<void(const Record&, int64_t dropped_before, Message*)>;

  FanOutWriter(FanOut<Record>* fan_out, size_t capacity, Convert convert)
      : fan_out_(fan_out), convert_(std::move(convert)) {
    {
      // Held so that a publication racing with construction waits for subscription_.
      absl::MutexLock lock(&mu_);
      subscription_ = fan_out_->Subscribe(capacity, [this] { Pump(); });
    }
    Pump();
  }

  void OnWriteDone(bool ok) override {
    {
      absl::MutexLock lock(&mu_);
      writing_ = false;
      if (!ok) broken_ = true;
    }
    Pump();
  }

  void OnCancel() override {
    {
      absl::MutexLock lock(&mu_);
      broken_ = true;
    }
    Pump();
  }

  void OnDone() override {
    fan_out_->Unsubscribe(subscription_);
    delete this;
  }

 private:
  // Starts the next write or finishes; never blocks. Called from gRPC and publisher threads.
  void Pump() {
    enum class Action { kWrite, kFinishOk, kFinishCancelled };
    Action action;
    {
      absl::MutexLock lock(&mu_);
      if (subscription_ == nullptr || writing_ || finished_) return;
      if (broken_) {
        finished_ = true;
        action = Action::kFinishCancelled;
      } else {
        int64_t dropped = 0;
        std::optional<Record> item = subscription_->Pop(&dropped);
        if (item.has_value()) {
          message_.Clear();
          convert_(*item, dropped, &message_);
          writing_ = true;
          action = Action::kWrite;
        } else if (subscription_->closed()) {
          finished_ = true;
          action = Action::kFinishOk;
        } else {
          return;
        }
      }
    }
    switch (action) {
      case Action::kWrite:
        this->StartWrite(&message_);
        break;
      case Action::kFinishOk:
        this->Finish(grpc::Status::OK);
        break;
      case Action::kFinishCancelled:
        this->Finish(ToGrpcStatus(absl::CancelledError("stream cancelled")));
        break;
    }
  }

  FanOut<Record>* const fan_out_;
  const Convert convert_;
  absl::Mutex mu_;
  std::shared_ptr<typename FanOut<Record>::Subscription> subscription_ ABSL_GUARDED_BY(mu_);
  bool writing_ ABSL_GUARDED_BY(mu_) = false;
  bool broken_ ABSL_GUARDED_BY(mu_) = false;
  bool finished_ ABSL_GUARDED_BY(mu_) = false;
  Message message_;  // owned by the write in flight
};

// Writes a finished blob in chunks; the blob is produced on the executor and handed over with
// Begin. The first chunk carries the header.
class ChunkWriter final : public grpc::ServerWriteReactor<v1::MapChunk> {
 public:
  void Begin(absl::StatusOr<std::string> blob, const std::string& name) {
    if (!blob.ok()) {
      Finish(ToGrpcStatus(blob.status()));
      return;
    }
    blob_ = std::move(*blob);
    chunk_.set_format_version(kMapArchiveVersion);
    chunk_.set_map_name(name);
    chunk_.set_total_bytes(blob_.size());
    WriteNext();
  }
  void OnWriteDone(bool ok) override {
    if (!ok) {
      Finish(ToGrpcStatus(absl::CancelledError("stream cancelled")));
      return;
    }
    if (offset_ >= blob_.size()) {
      Finish(grpc::Status::OK);
      return;
    }
    chunk_.Clear();
    WriteNext();
  }
  void OnDone() override { delete this; }

 private:
  void WriteNext() {
    const size_t n = std::min(kMapChunkBytes, blob_.size() - offset_);
    chunk_.set_data(blob_.substr(offset_, n));
    offset_ += n;
    StartWrite(&chunk_);
  }
  std::string blob_;
  size_t offset_ = 0;
  v1::MapChunk chunk_;
};

// Collects the chunks of an import, then builds and stores the map on the executor.
class ImportReader final : public grpc::ServerReadReactor<v1::MapChunk> {
 public:
  ImportReader(Backend* backend, Executor* executor, v1::MapInfo* response)
      : backend_(backend), executor_(executor), response_(response) {
    StartRead(&chunk_);
  }
  void OnReadDone(bool ok) override {
    if (ok) {
      if (absl::Status s = Take(); !s.ok()) {
        Finish(ToGrpcStatus(s));
        return;
      }
      StartRead(&chunk_);
      return;
    }
    // End of the client's stream (or a broken one: then Finish is ignored by the client).
    if (!have_header_) {
      Finish(ToGrpcStatus(Invalid("chunks", "no chunk received")));
      return;
    }
    if (data_.size() != total_bytes_) {
      Finish(ToGrpcStatus(absl::DataLossError(absl::StrCat(
          "total_bytes: announced ", total_bytes_, " bytes, received ", data_.size()))));
      return;
    }
    const bool scheduled = executor_->Schedule([this] { Finish(ToGrpcStatus(Store())); });
    if (!scheduled) Finish(ToGrpcStatus(absl::UnavailableError("server shutting down")));
  }
  void OnDone() override { delete this; }

 private:
  absl::Status Take() {
    if (!have_header_) {
      if (chunk_.format_version() == kMapArchiveVersionUnverified) {
        return absl::FailedPreconditionError(absl::StrCat(
            "format_version: ", kMapArchiveVersionUnverified,
            " is refused: version-1 archives carry no checksum, so a damaged one cannot be told "
            "from a good one; this server reads version ",
            kMapArchiveVersion, " (export the map again from a database that holds it)"));
      }
      if (chunk_.format_version() != kMapArchiveVersion) {
        return absl::FailedPreconditionError(
            absl::StrCat("format_version: ", chunk_.format_version(),
                         " is not supported (this server reads version ", kMapArchiveVersion,
                         ")"));
      }
      if (absl::Status s = ValidateMapName(chunk_.map_name(), "map_name"); !s.ok()) return s;
      if (chunk_.total_bytes() > kMaxImportBytes) {
        return Invalid("total_bytes", absl::StrCat("at most ", kMaxImportBytes));
      }
      have_header_ = true;
      name_ = chunk_.map_name();
      total_bytes_ = chunk_.total_bytes();
    } else if (chunk_.format_version() != 0 && chunk_.format_version() != kMapArchiveVersion) {
      return Invalid("format_version", "changes between chunks");
    }
    if (data_.size() + chunk_.data().size() > total_bytes_) {
      return Invalid("data", "more bytes than total_bytes");
    }
    data_ += chunk_.data();
    return absl::OkStatus();
  }
  absl::Status Store() {
    absl::StatusOr<v1::MapArchive> archive = DecodeMapArchive(data_);
    if (!archive.ok()) return archive.status();
    absl::StatusOr<core::GraphMap> map = MapFromProto(*archive);
    if (!map.ok()) return map.status();
    absl::StatusOr<std::optional<storage::GlobalPoses>> global = GlobalPosesFromProto(*archive);
    if (!global.ok()) return global.status();
    absl::StatusOr<storage::MapInfo> info =
        backend_->ImportMapWithGlobalPoses(name_, *map, *global);
    if (!info.ok()) return info.status();
    ToProto(*info, response_);
    return absl::OkStatus();
  }

  Backend* const backend_;
  Executor* const executor_;
  v1::MapInfo* const response_;
  v1::MapChunk chunk_;
  bool have_header_ = false;
  std::string name_;
  uint64_t total_bytes_ = 0;
  std::string data_;
};

bool Finite(double v) { return std::isfinite(v); }

// The node's stored global pose, when the map has one for it.
void AddGlobalPose(const storage::StoredMap& map, core::NodeId id, v1::Node* out) {
  if (!map.global.has_value()) return;
  auto it = map.global->nodes.find(id);
  if (it != map.global->nodes.end()) ToProto(it->second, map.global_stale(), out);
}

// The answer of Relocalize on the wire: the hypotheses with their point-level evidence.
void RelocalizeAnswerToProto(const RelocalizeAnswer& answer, v1::RelocalizeResponse* out) {
  const core::VerifiedRelocalizationResult& r = answer.result;
  const double best = r.hypotheses.empty() ? 0.0 : r.hypotheses.front().evidence.score;
  for (const core::VerifiedRelocalizationHypothesis& h : r.hypotheses) {
    v1::Hypothesis* p = out->add_hypotheses();
    ToProto(h.hypothesis, p);
    if (!answer.verified) continue;
    const core::PointMatchResult& e = h.evidence;
    v1::Verification* v = p->mutable_verification();
    v->set_score(e.score);
    v->set_inlier_fraction(e.InlierFraction());
    v->set_violation_fraction(e.ViolationFraction());
    v->set_inliers(e.forward.inliers + e.backward.inliers);
    v->set_violations(e.forward.violations + e.backward.violations);
    v->set_visible_points(e.forward.visible + e.backward.visible);
    v->set_rms_m(e.rms_m);
    v->set_relative_score(best > 0.0 ? e.score / best : 0.0);
  }
  out->set_ambiguous(r.ambiguous);
  out->set_num_segments(answer.num_segments);
  out->set_status(r.hypotheses.empty() ? v1::POSE_STATUS_LOST
                                       : ToProto(r.hypotheses.front().hypothesis.status));
  out->set_verified(answer.verified);
  out->set_confidence(answer.verified ? r.confidence : 0.0);
  out->set_confident(answer.verified && r.confident);
  out->set_reason(answer.reason);
  out->set_nodes_searched(r.nodes_matched);
  out->set_map_nodes(r.map_nodes);
  out->set_hypotheses_verified(r.verified);
  out->set_hypotheses_rejected(r.rejected);
}

}  // namespace

absl::Status ValidateMapName(const std::string& name, const std::string& field) {
  if (name.empty()) return Invalid(field, "required");
  if (name.size() > static_cast<size_t>(kMaxNameLength)) {
    return Invalid(field, absl::StrCat("at most ", kMaxNameLength, " characters"));
  }
  for (unsigned char c : name) {
    if (c < 0x20 || c == 0x7f) return Invalid(field, "control characters are not allowed");
  }
  return absl::OkStatus();
}

// --- LocalizationService ---

grpc::ServerWriteReactor<v1::PoseUpdate>* LocalizationService::StreamPoses(
    grpc::CallbackServerContext* context, const v1::StreamPosesRequest* request) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) {
    return new FailedWriter<v1::PoseUpdate>(s);
  }
  if (request->queue_size() < 0 || request->queue_size() > kMaxPoseQueue) {
    return new FailedWriter<v1::PoseUpdate>(
        Invalid("queue_size", absl::StrCat("must be in [0, ", kMaxPoseQueue, "]")));
  }
  const int capacity = request->queue_size() == 0 ? kDefaultPoseQueue : request->queue_size();
  return new FanOutWriter<PoseRecord, v1::PoseUpdate>(
      &backend_->poses(), static_cast<size_t>(capacity),
      [](const PoseRecord& record, int64_t dropped, v1::PoseUpdate* out) {
        ToProto(record, out);
        out->set_dropped_before(dropped);
      });
}

grpc::ServerUnaryReactor* LocalizationService::Relocalize(grpc::CallbackServerContext* context,
                                                          const v1::RelocalizeRequest* request,
                                                          v1::RelocalizeResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  RelocalizeQuery query;
  if (!request->map_name().empty()) {
    if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
      return Reject(context, s);
    }
    query.map_name = request->map_name();
  }
  switch (request->input_case()) {
    case v1::RelocalizeRequest::kScan: {
      absl::StatusOr<core::Scan> scan = ScanFromProto(request->scan(), "scan");
      if (!scan.ok()) return Reject(context, scan.status());
      query.scan = std::move(*scan);
      break;
    }
    case v1::RelocalizeRequest::kSegments: {
      absl::StatusOr<core::SegmentScan> segments =
          SegmentScanFromProto(request->segments(), "segments");
      if (!segments.ok()) return Reject(context, segments.status());
      query.segments = std::move(*segments);
      break;
    }
    default:
      return Reject(context, Invalid("input", "a scan or segments is required"));
  }
  if (request->max_hypotheses() < 0 || request->max_hypotheses() > kMaxHypotheses) {
    return Reject(context,
                  Invalid("max_hypotheses", absl::StrCat("must be in [0, ", kMaxHypotheses, "]")));
  }
  query.max_hypotheses = request->max_hypotheses() == 0 ? 5 : request->max_hypotheses();
  if (request->has_prior()) {
    core::PoseHypothesis prior;
    if (request->prior().frame() < 0) return Reject(context, Invalid("prior.frame", "must be >= 0"));
    prior.frame = request->prior().frame();
    absl::StatusOr<core::Pose2> pose = PoseFromProto(request->prior().pose(), "prior.pose");
    if (!pose.ok()) return Reject(context, pose.status());
    prior.pose = *pose;
    absl::StatusOr<Eigen::Matrix3d> cov =
        CovarianceFromProto(request->prior().covariance(), "prior.covariance");
    if (!cov.ok()) return Reject(context, cov.status());
    prior.covariance = *cov;
    query.prior = prior;
  }
  // The call's deadline bounds the search: the worker stops within one candidate's work once it
  // passed or the client went away (the context outlives the work: Defer finishes the call
  // after it).
  const std::chrono::system_clock::time_point deadline = context->deadline();
  query.check = [context, deadline]() -> absl::Status {
    if (deadline != std::chrono::system_clock::time_point::max() &&
        std::chrono::system_clock::now() >= deadline) {
      return absl::DeadlineExceededError("Relocalize: the deadline passed during the search");
    }
    if (context->IsCancelled()) return absl::CancelledError("Relocalize: cancelled by the client");
    return absl::OkStatus();
  };
  return Defer(context, executor_, [this, query = std::move(query), response] {
    absl::StatusOr<RelocalizeAnswer> answer = backend_->Relocalize(query);
    if (!answer.ok()) return answer.status();
    RelocalizeAnswerToProto(*answer, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* LocalizationService::SetMode(grpc::CallbackServerContext* context,
                                                       const v1::SetModeRequest* request,
                                                       v1::SetModeResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) return Reject(context, s);
  absl::StatusOr<core::EngineMode> mode = ModeFromProto(request->mode(), "mode");
  if (!mode.ok()) return Reject(context, mode.status());
  if (*mode == core::EngineMode::kLocalizeOnly || !request->map_name().empty()) {
    if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
      return Reject(context, s);
    }
  }
  if ((*mode == core::EngineMode::kChained || *mode == core::EngineMode::kBestMatch) &&
      !request->map_name().empty()) {
    return Reject(context, Invalid("map_name", "only MAPPING and LOCALIZE_ONLY use a map"));
  }
  return Defer(context, executor_,
               [this, mode = *mode, name = request->map_name(), response] {
                 if (absl::Status s = backend_->SetMode(mode, name); !s.ok()) return s;
                 response->set_mode(ToProto(mode));
                 response->set_map_name(name);
                 return absl::OkStatus();
               });
}

grpc::ServerUnaryReactor* LocalizationService::GetStatus(grpc::CallbackServerContext* context,
                                                         const v1::GetStatusRequest* /*request*/,
                                                         v1::GetStatusResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  // Reads published state only: no need to leave the reaction.
  const BackendStatus status = backend_->GetStatus();
  response->set_serving(status.serving);
  response->set_mode(ToProto(status.mode));
  response->set_map_name(status.map_name);
  response->set_scanner_model(status.has_scanner ? status.scanner_model : "");
  response->set_scanner_health(status.has_scanner ? hw::HealthStateName(status.scanner_health.state)
                                                  : "none");
  response->set_scanner_reason(status.scanner_health.reason);
  response->set_scans_processed(status.scans_processed);
  response->set_poses_published(backend_->poses().published());
  response->set_subscribers(backend_->poses().num_subscribers());
  response->set_poses_dropped(backend_->poses().dropped());
  if (status.last_pose.has_value()) ToProto(*status.last_pose, response->mutable_last_pose());
  ToProto(absl::ToDoubleSeconds(status.start_time - absl::UnixEpoch()),
          response->mutable_server_start());
  response->set_map_nodes(status.map_nodes);
  response->set_last_error(status.last_error);
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

// --- MapService ---

grpc::ServerUnaryReactor* MapService::ListMaps(grpc::CallbackServerContext* context,
                                               const v1::ListMapsRequest* /*request*/,
                                               v1::ListMapsResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  return Defer(context, executor_, [this, response] {
    absl::StatusOr<std::vector<storage::MapInfo>> maps = backend_->ListMaps();
    if (!maps.ok()) return maps.status();
    for (const storage::MapInfo& info : *maps) ToProto(info, response->add_maps());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::CreateMap(grpc::CallbackServerContext* context,
                                                const v1::CreateMapRequest* request,
                                                v1::MapInfo* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->name(), "name"); !s.ok()) {
    return Reject(context, s);
  }
  return Defer(context, executor_, [this, name = request->name(), response] {
    absl::StatusOr<storage::MapInfo> info = backend_->CreateMap(name);
    if (!info.ok()) return info.status();
    ToProto(*info, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::DeleteMap(grpc::CallbackServerContext* context,
                                                const v1::DeleteMapRequest* request,
                                                v1::DeleteMapResponse* /*response*/) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->name(), "name"); !s.ok()) {
    return Reject(context, s);
  }
  return Defer(context, executor_,
               [this, name = request->name()] { return backend_->DeleteMap(name); });
}

grpc::ServerUnaryReactor* MapService::GetMap(grpc::CallbackServerContext* context,
                                             const v1::GetMapRequest* request,
                                             v1::MapInfo* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->name(), "name"); !s.ok()) {
    return Reject(context, s);
  }
  return Defer(context, executor_, [this, name = request->name(), response] {
    absl::StatusOr<storage::MapInfo> info = backend_->GetMap(name);
    if (!info.ok()) return info.status();
    ToProto(*info, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::ListNodes(grpc::CallbackServerContext* context,
                                                const v1::ListNodesRequest* request,
                                                v1::ListNodesResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
    return Reject(context, s);
  }
  if (request->frame() < -1) return Reject(context, Invalid("frame", "must be >= -1"));
  if (!Finite(request->radius_m()) || request->radius_m() < 0.0) {
    return Reject(context, Invalid("radius_m", "must be finite and >= 0"));
  }
  if (!Finite(request->x_m()) || !Finite(request->y_m())) {
    return Reject(context, Invalid("x_m", "x_m and y_m must be finite"));
  }
  if (request->frame() == -1 && request->radius_m() > 0.0) {
    return Reject(context, Invalid("frame", "a radius query needs a frame"));
  }
  return Defer(context, executor_, [this, request = *request, response] {
    absl::StatusOr<storage::StoredMap> stored =
        backend_->LoadStoredMap(request.map_name(), request.include_scans());
    if (!stored.ok()) return stored.status();
    const core::GraphMap* map = &stored->graph;
    std::vector<core::NodeId> ids;
    if (request.frame() == -1) {
      ids = map->NodeIds();
    } else if (request.radius_m() > 0.0) {
      absl::StatusOr<std::vector<core::NodeId>> found = map->NodesWithinRadius(
          request.frame(), Eigen::Vector2d(request.x_m(), request.y_m()), request.radius_m());
      if (!found.ok()) return found.status();
      ids = std::move(*found);
    } else {
      absl::StatusOr<std::vector<core::NodeId>> found = map->NodesInFrame(request.frame());
      if (!found.ok()) return found.status();
      ids = std::move(*found);
    }
    for (core::NodeId id : ids) {
      v1::Node* node = response->add_nodes();
      ToProto(*map->FindNode(id), request.include_scans(), node);
      AddGlobalPose(*stored, id, node);
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::GetNode(grpc::CallbackServerContext* context,
                                              const v1::GetNodeRequest* request,
                                              v1::Node* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
    return Reject(context, s);
  }
  if (request->node() < 0) return Reject(context, Invalid("node", "must be >= 0"));
  return Defer(context, executor_, [this, request = *request, response] {
    absl::StatusOr<storage::StoredMap> stored =
        backend_->LoadStoredMap(request.map_name(), request.include_scan());
    if (!stored.ok()) return stored.status();
    const core::Node* node = stored->graph.FindNode(request.node());
    if (node == nullptr) {
      return absl::NotFoundError(
          absl::StrCat("node ", request.node(), " is not in map '", request.map_name(), "'"));
    }
    ToProto(*node, request.include_scan(), response);
    AddGlobalPose(*stored, node->id, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::ListEdges(grpc::CallbackServerContext* context,
                                                const v1::ListEdgesRequest* request,
                                                v1::ListEdgesResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
    return Reject(context, s);
  }
  if (request->node() < -1) return Reject(context, Invalid("node", "must be >= -1"));
  return Defer(context, executor_, [this, request = *request, response] {
    absl::StatusOr<core::GraphMap> map = backend_->LoadMap(request.map_name(), false);
    if (!map.ok()) return map.status();
    std::vector<core::Edge> edges;
    if (request.node() == -1) {
      edges = map->Edges();
    } else {
      absl::StatusOr<std::vector<core::Edge>> out = map->OutgoingEdges(request.node());
      if (!out.ok()) return out.status();
      absl::StatusOr<std::vector<core::Edge>> in = map->IncomingEdges(request.node());
      if (!in.ok()) return in.status();
      edges = std::move(*out);
      edges.insert(edges.end(), in->begin(), in->end());
    }
    for (const core::Edge& e : edges) ToProto(e, response->add_edges());
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MapService::FindRoute(grpc::CallbackServerContext* context,
                                                const v1::FindRouteRequest* request,
                                                v1::Route* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->map_name(), "map_name"); !s.ok()) {
    return Reject(context, s);
  }
  if (request->from() < 0) return Reject(context, Invalid("from", "must be >= 0"));
  if (request->to() < 0) return Reject(context, Invalid("to", "must be >= 0"));
  return Defer(context, executor_, [this, request = *request, response] {
    absl::StatusOr<core::GraphMap> map = backend_->LoadMap(request.map_name(), false);
    if (!map.ok()) return map.status();
    core::RouteOptions options;
    options.allow_reverse = request.allow_reverse();
    absl::StatusOr<core::Route> route = map->ShortestRoute(request.from(), request.to(), options);
    if (!route.ok()) return route.status();
    ToProto(*route, response);
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::MapChunk>* MapService::ExportMap(grpc::CallbackServerContext* context,
                                                              const v1::ExportMapRequest* request) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) {
    return new FailedWriter<v1::MapChunk>(s);
  }
  if (absl::Status s = ValidateMapName(request->name(), "name"); !s.ok()) {
    return new FailedWriter<v1::MapChunk>(s);
  }
  auto* writer = new ChunkWriter();
  const std::string name = request->name();
  auto work = [this, writer, name] {
    absl::StatusOr<storage::StoredMap> map = backend_->LoadStoredMap(name, true);
    if (!map.ok()) {
      writer->Begin(map.status(), name);
      return;
    }
    v1::MapArchive archive;
    ToProto(map->graph, &archive);
    GlobalPosesToProto(*map, &archive);
    absl::StatusOr<std::string> blob = EncodeMapArchive(archive);
    if (!blob.ok()) {
      writer->Begin(absl::InternalError(blob.status().message()), name);
      return;
    }
    writer->Begin(std::move(*blob), name);
  };
  if (!executor_->Schedule(work)) {
    writer->Begin(absl::UnavailableError("server shutting down"), name);
  }
  return writer;
}

grpc::ServerReadReactor<v1::MapChunk>* MapService::ImportMap(grpc::CallbackServerContext* context,
                                                             v1::MapInfo* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) {
    return new internal::FailedReader<v1::MapChunk>(s);
  }
  return new ImportReader(backend_, executor_, response);
}

grpc::ServerUnaryReactor* MapService::OptimizeMap(grpc::CallbackServerContext* context,
                                                  const v1::OptimizeMapRequest* request,
                                                  v1::OptimizeMapResponse* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) return Reject(context, s);
  if (absl::Status s = ValidateMapName(request->name(), "name"); !s.ok()) {
    return Reject(context, s);
  }
  const absl::Time deadline = absl::FromChrono(context->deadline());
  return Defer(context, executor_, [this, name = request->name(), deadline, response] {
    absl::StatusOr<OptimizeSummary> summary = backend_->OptimizeMap(name, deadline);
    if (!summary.ok()) return summary.status();
    ToProto(summary->map, response->mutable_map());
    const core::LoopClosureStats& s = summary->stats;
    response->set_nodes(summary->nodes);
    response->set_frames_before(summary->frames_before);
    response->set_components_after(summary->components_after);
    response->set_largest_component_nodes(summary->largest_component_nodes);
    response->set_loop_candidates(s.candidates_within + s.candidates_across +
                                  s.candidates_proximity);
    response->set_loops_verified(s.matched);
    response->set_loops_accepted(s.accepted);
    response->set_loops_switched_off(s.switched_off);
    response->set_optimization_rounds(s.rounds);
    response->set_time_s(summary->time_s);
    response->set_optimization_time_s(summary->optimization_time_s);
    return absl::OkStatus();
  });
}

// --- ScannerService ---

grpc::ServerUnaryReactor* ScannerService::GetScannerInfo(
    grpc::CallbackServerContext* context, const v1::GetScannerInfoRequest* /*request*/,
    v1::ScannerInfo* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) return Reject(context, s);
  return Defer(context, executor_, [this, response] {
    absl::StatusOr<ScannerState> state = backend_->GetScanner();
    if (!state.ok()) return state.status();
    ToProto(*state, response);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* ScannerService::Configure(grpc::CallbackServerContext* context,
                                                    const v1::ConfigureRequest* request,
                                                    v1::ScannerInfo* response) {
  if (absl::Status s = Authorize(auth_, context, Access::kWrite); !s.ok()) return Reject(context, s);
  const struct {
    const char* name;
    double value;
  } fields[] = {{"sampling_rate_hz", request->sampling_rate_hz()},
                {"mirror_speed_rpm", request->mirror_speed_rpm()},
                {"max_range_m", request->max_range_m()}};
  for (const auto& f : fields) {
    if (!Finite(f.value) || f.value < 0.0) {
      return Reject(context, Invalid(f.name, "must be finite and >= 0 (0: unchanged)"));
    }
  }
  return Defer(context, executor_, [this, request = *request, response] {
    absl::StatusOr<ScannerState> state = backend_->GetScanner();
    if (!state.ok()) return state.status();
    hw::ScannerConfig config = state->config;
    if (request.sampling_rate_hz() > 0.0) config.sampling_rate_hz = request.sampling_rate_hz();
    if (request.mirror_speed_rpm() > 0.0) config.mirror_speed_rpm = request.mirror_speed_rpm();
    if (request.max_range_m() > 0.0) config.max_range_m = request.max_range_m();
    if (request.set_laser()) config.laser_on = request.laser_on();
    state = backend_->ConfigureScanner(config);
    if (!state.ok()) return state.status();
    ToProto(*state, response);
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::ScanUpdate>* ScannerService::StreamScans(
    grpc::CallbackServerContext* context, const v1::StreamScansRequest* request) {
  if (absl::Status s = Authorize(auth_, context, Access::kRead); !s.ok()) {
    return new FailedWriter<v1::ScanUpdate>(s);
  }
  const bool raw = request->include_raw() || !request->include_segments();
  const bool segments = request->include_segments() || !request->include_raw();
  return new FanOutWriter<ScanRecord, v1::ScanUpdate>(
      &backend_->scans(), static_cast<size_t>(4),
      [raw, segments](const ScanRecord& record, int64_t dropped, v1::ScanUpdate* out) {
        if (raw) ToProto(record.scan, record.sequence, out->mutable_scan());
        if (segments) ToProto(record.segments, out->mutable_segments());
        out->set_dropped_before(dropped);
      });
}

}  // namespace panoloc::server
