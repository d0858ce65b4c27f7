#include "client/client.h"

#include <algorithm>
#include <chrono>
#include <fstream>
#include <sstream>
#include <utility>

namespace panoloc::client {
namespace {

namespace v1 = panoloc::v1;

constexpr size_t kChunkBytes = 64 * 1024;

std::chrono::system_clock::time_point DeadlineIn(absl::Duration d) {
  return std::chrono::system_clock::now() +
         std::chrono::microseconds(absl::ToInt64Microseconds(d));
}

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError("cannot read " + path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

}  // namespace

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

// Reads a server stream until it ends or `on_message` returns false (then the call is
// cancelled). A stop asked for by the caller and the end of the call's duration are success.
template <typename Message>
absl::Status DrainStream(grpc::ClientContext& context, grpc::ClientReader<Message>& reader,
                         const std::function<bool(const Message&)>& on_message) {
  Message message;
  bool stopped = false;
  while (reader.Read(&message)) {
    if (!on_message(message)) {
      stopped = true;
      context.TryCancel();
      break;
    }
  }
  grpc::Status status = reader.Finish();
  if (stopped || status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
    return absl::OkStatus();
  }
  return FromGrpcStatus(status);
}

absl::StatusOr<std::unique_ptr<Client>> Client::Create(const std::string& address,
                                                       const ClientOptions& options) {
  if (address.empty()) return absl::InvalidArgumentError("server: address required");
  if (options.deadline <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("deadline: must be > 0");
  }
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
  if (!options.tls_ca_file.empty()) {
    grpc::SslCredentialsOptions ssl;
    absl::StatusOr<std::string> ca = ReadFile(options.tls_ca_file);
    if (!ca.ok()) return ca.status();
    ssl.pem_root_certs = *ca;
    if (!options.tls_cert_file.empty()) {
      absl::StatusOr<std::string> cert = ReadFile(options.tls_cert_file);
      if (!cert.ok()) return cert.status();
      absl::StatusOr<std::string> key = ReadFile(options.tls_key_file);
      if (!key.ok()) return key.status();
      ssl.pem_cert_chain = *cert;
      ssl.pem_private_key = *key;
    }
    credentials = grpc::SslCredentials(ssl);
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(kMaxReceiveMessageBytes);
  return std::make_unique<Client>(grpc::CreateCustomChannel(address, credentials, args), options);
}

Client::Client(std::shared_ptr<grpc::Channel> channel, const ClientOptions& options)
    : options_(options),
      channel_(std::move(channel)),
      localization_(v1::LocalizationService::NewStub(channel_)),
      maps_(v1::MapService::NewStub(channel_)),
      scanner_(v1::ScannerService::NewStub(channel_)),
      batch_(v1::BatchService::NewStub(channel_)) {}

void Client::Prepare(grpc::ClientContext& context, absl::Duration d) const {
  context.set_deadline(DeadlineIn(d));
  if (!options_.token.empty()) context.AddMetadata("authorization", "Bearer " + options_.token);
}

// Unary calls: one context with the deadline, the status converted.
#define PANOLOC_UNARY(stub, method, request, response_type)       \
  grpc::ClientContext context;                                   \
  Prepare(context);                                          \
  response_type response;                                        \
  grpc::Status status = stub->method(&context, request, &response); \
  if (!status.ok()) return FromGrpcStatus(status);

absl::StatusOr<v1::GetStatusResponse> Client::GetStatus() {
  PANOLOC_UNARY(localization_, GetStatus, v1::GetStatusRequest(), v1::GetStatusResponse);
  return response;
}

absl::StatusOr<v1::RelocalizeResponse> Client::Relocalize(const v1::RelocalizeRequest& request) {
  PANOLOC_UNARY(localization_, Relocalize, request, v1::RelocalizeResponse);
  return response;
}

absl::StatusOr<v1::SetModeResponse> Client::SetMode(v1::Mode mode, const std::string& map_name) {
  v1::SetModeRequest request;
  request.set_mode(mode);
  request.set_map_name(map_name);
  PANOLOC_UNARY(localization_, SetMode, request, v1::SetModeResponse);
  return response;
}

absl::Status Client::StreamPoses(absl::Duration duration, int queue_size,
                                 const std::function<bool(const v1::PoseUpdate&)>& on_pose) {
  grpc::ClientContext context;
  Prepare(context, duration);
  v1::StreamPosesRequest request;
  request.set_queue_size(queue_size);
  std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> reader =
      localization_->StreamPoses(&context, request);
  return DrainStream(context, *reader, on_pose);
}

absl::StatusOr<std::vector<v1::MapInfo>> Client::ListMaps() {
  PANOLOC_UNARY(maps_, ListMaps, v1::ListMapsRequest(), v1::ListMapsResponse);
  return std::vector<v1::MapInfo>(response.maps().begin(), response.maps().end());
}

absl::StatusOr<v1::MapInfo> Client::CreateMap(const std::string& name) {
  v1::CreateMapRequest request;
  request.set_name(name);
  PANOLOC_UNARY(maps_, CreateMap, request, v1::MapInfo);
  return response;
}

absl::Status Client::DeleteMap(const std::string& name) {
  v1::DeleteMapRequest request;
  request.set_name(name);
  PANOLOC_UNARY(maps_, DeleteMap, request, v1::DeleteMapResponse);
  return absl::OkStatus();
}

absl::StatusOr<v1::MapInfo> Client::GetMap(const std::string& name) {
  v1::GetMapRequest request;
  request.set_name(name);
  PANOLOC_UNARY(maps_, GetMap, request, v1::MapInfo);
  return response;
}

absl::StatusOr<std::vector<v1::Node>> Client::ListNodes(const v1::ListNodesRequest& request) {
  PANOLOC_UNARY(maps_, ListNodes, request, v1::ListNodesResponse);
  return std::vector<v1::Node>(response.nodes().begin(), response.nodes().end());
}

absl::StatusOr<v1::OptimizeMapResponse> Client::OptimizeMap(const std::string& name,
                                                            absl::Duration deadline) {
  v1::OptimizeMapRequest request;
  request.set_name(name);
  grpc::ClientContext context;
  Prepare(context, deadline);
  v1::OptimizeMapResponse response;
  grpc::Status status = maps_->OptimizeMap(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  return response;
}

absl::StatusOr<v1::Node> Client::GetNode(const std::string& map_name, int64_t node,
                                         bool include_scan) {
  v1::GetNodeRequest request;
  request.set_map_name(map_name);
  request.set_node(node);
  request.set_include_scan(include_scan);
  PANOLOC_UNARY(maps_, GetNode, request, v1::Node);
  return response;
}

absl::StatusOr<std::vector<v1::Edge>> Client::ListEdges(const std::string& map_name,
                                                        int64_t node) {
  v1::ListEdgesRequest request;
  request.set_map_name(map_name);
  request.set_node(node);
  PANOLOC_UNARY(maps_, ListEdges, request, v1::ListEdgesResponse);
  return std::vector<v1::Edge>(response.edges().begin(), response.edges().end());
}

absl::StatusOr<v1::Route> Client::FindRoute(const std::string& map_name, int64_t from, int64_t to,
                                            bool allow_reverse) {
  v1::FindRouteRequest request;
  request.set_map_name(map_name);
  request.set_from(from);
  request.set_to(to);
  request.set_allow_reverse(allow_reverse);
  PANOLOC_UNARY(maps_, FindRoute, request, v1::Route);
  return response;
}

absl::StatusOr<v1::ScannerInfo> Client::GetScannerInfo() {
  PANOLOC_UNARY(scanner_, GetScannerInfo, v1::GetScannerInfoRequest(), v1::ScannerInfo);
  return response;
}

absl::StatusOr<v1::ScannerInfo> Client::Configure(const v1::ConfigureRequest& request) {
  PANOLOC_UNARY(scanner_, Configure, request, v1::ScannerInfo);
  return response;
}

absl::StatusOr<ExportedMap> Client::ExportMap(const std::string& name) {
  grpc::ClientContext context;
  Prepare(context);
  v1::ExportMapRequest request;
  request.set_name(name);
  std::unique_ptr<grpc::ClientReader<v1::MapChunk>> reader = maps_->ExportMap(&context, request);
  ExportedMap out;
  v1::MapChunk chunk;
  bool first = true;
  uint64_t total_bytes = 0;
  while (reader->Read(&chunk)) {
    if (first) {
      out.format_version = chunk.format_version();
      out.map_name = chunk.map_name();
      total_bytes = chunk.total_bytes();
      first = false;
    }
    out.data += chunk.data();
  }
  if (grpc::Status status = reader->Finish(); !status.ok()) return FromGrpcStatus(status);
  if (first) return absl::DataLossError("export: the server sent no chunk");
  if (out.data.size() != total_bytes) {
    return absl::DataLossError(absl::StrCat("export: the server announced ", total_bytes,
                                            " bytes, sent ", out.data.size()));
  }
  return out;
}

absl::StatusOr<v1::MapInfo> Client::ImportMap(const std::string& name, const ExportedMap& map) {
  grpc::ClientContext context;
  Prepare(context);
  v1::MapInfo response;
  std::unique_ptr<grpc::ClientWriter<v1::MapChunk>> writer =
      maps_->ImportMap(&context, &response);
  size_t offset = 0;
  do {
    v1::MapChunk chunk;
    if (offset == 0) {
      chunk.set_format_version(map.format_version);
      chunk.set_map_name(name);
      chunk.set_total_bytes(map.data.size());
    }
    const size_t n = std::min(kChunkBytes, map.data.size() - offset);
    chunk.set_data(map.data.substr(offset, n));
    offset += n;
    if (!writer->Write(chunk)) break;  // the server finished early; Finish says why
  } while (offset < map.data.size());
  writer->WritesDone();
  if (grpc::Status status = writer->Finish(); !status.ok()) return FromGrpcStatus(status);
  return response;
}

absl::Status Client::StreamScans(const v1::StreamScansRequest& request, absl::Duration duration,
                                 const std::function<bool(const v1::ScanUpdate&)>& on_scan) {
  grpc::ClientContext context;
  Prepare(context, duration);
  std::unique_ptr<grpc::ClientReader<v1::ScanUpdate>> reader =
      scanner_->StreamScans(&context, request);
  return DrainStream(context, *reader, on_scan);
}

absl::StatusOr<v1::Job> Client::SubmitLog(
    const v1::JobHeader& header, const std::string& log_bytes, absl::Duration duration,
    const std::function<void(size_t sent, size_t total)>& on_progress) {
  grpc::ClientContext context;
  Prepare(context, duration);
  v1::Job response;
  std::unique_ptr<grpc::ClientWriter<v1::SubmitJobRequest>> writer =
      batch_->SubmitJob(&context, &response);
  v1::SubmitJobRequest request;
  *request.mutable_header() = header;
  bool open = writer->Write(request);
  for (size_t offset = 0; open && offset < log_bytes.size();) {
    const size_t n = std::min(kChunkBytes, log_bytes.size() - offset);
    request.set_carmen_log_chunk(log_bytes.substr(offset, n));
    offset += n;
    open = writer->Write(request);  // false: the server finished early; Finish says why
    if (on_progress) on_progress(offset, log_bytes.size());
  }
  writer->WritesDone();
  if (grpc::Status status = writer->Finish(); !status.ok()) return FromGrpcStatus(status);
  return response;
}

absl::StatusOr<v1::Job> Client::SubmitScans(const v1::JobHeader& header,
                                            const std::vector<v1::Scan>& scans,
                                            absl::Duration duration) {
  grpc::ClientContext context;
  Prepare(context, duration);
  v1::Job response;
  std::unique_ptr<grpc::ClientWriter<v1::SubmitJobRequest>> writer =
      batch_->SubmitJob(&context, &response);
  v1::SubmitJobRequest request;
  *request.mutable_header() = header;
  bool open = writer->Write(request);
  for (size_t i = 0; open && i < scans.size(); ++i) {
    *request.mutable_scan() = scans[i];
    open = writer->Write(request);
  }
  writer->WritesDone();
  if (grpc::Status status = writer->Finish(); !status.ok()) return FromGrpcStatus(status);
  return response;
}

absl::StatusOr<v1::Job> Client::GetJob(int64_t id) {
  v1::GetJobRequest request;
  request.set_id(id);
  PANOLOC_UNARY(batch_, GetJob, request, v1::Job);
  return response;
}

absl::StatusOr<std::vector<v1::Job>> Client::ListJobs() {
  PANOLOC_UNARY(batch_, ListJobs, v1::ListJobsRequest(), v1::ListJobsResponse);
  return std::vector<v1::Job>(response.jobs().begin(), response.jobs().end());
}

absl::StatusOr<v1::Job> Client::CancelJob(int64_t id) {
  v1::CancelJobRequest request;
  request.set_id(id);
  PANOLOC_UNARY(batch_, CancelJob, request, v1::Job);
  return response;
}

absl::Status Client::StreamResults(int64_t id, int64_t from_sequence, absl::Duration duration,
                                   const std::function<bool(const v1::PoseUpdate&)>& on_pose) {
  grpc::ClientContext context;
  Prepare(context, duration);
  v1::StreamResultsRequest request;
  request.set_id(id);
  request.set_from_sequence(from_sequence);
  std::unique_ptr<grpc::ClientReader<v1::PoseUpdate>> reader =
      batch_->StreamResults(&context, request);
  return DrainStream(context, *reader, on_pose);
}

#undef PANOLOC_UNARY

}  // namespace panoloc::client
