#ifndef PANOLOC_SERVER_BATCH_SERVICE_H_
#define PANOLOC_SERVER_BATCH_SERVICE_H_

#include <cstddef>

#include <grpcpp/grpcpp.h>

#include "panoloc/v1/batch.grpc.pb.h"
#include "server/auth.h"
#include "server/batch_runner.h"
#include "server/executor.h"

namespace panoloc::server {

// Limits of an upload, so that no client can exhaust the server.
inline constexpr size_t kMaxUploadLogBytes = 512u * 1024 * 1024;       // as sent (maybe gzip)
inline constexpr int64_t kMaxDecompressedLogBytes = int64_t{1} << 30;  // once gunzipped

// BatchService on the callback API (see batch.proto). Requests are validated in the reaction;
// everything that touches SQLite or parses a log runs on the executor; jobs run on the
// BatchRunner's own workers. Does not own the runner or the executor.
class BatchService final : public panoloc::v1::BatchService::CallbackService {
 public:
  BatchService(BatchRunner* runner, Executor* executor, const Authorizer* auth = nullptr)
      : runner_(runner), executor_(executor), auth_(auth) {}

  grpc::ServerReadReactor<panoloc::v1::SubmitJobRequest>* SubmitJob(
      grpc::CallbackServerContext* context, panoloc::v1::Job* response) override;
  grpc::ServerUnaryReactor* GetJob(grpc::CallbackServerContext* context,
                                   const panoloc::v1::GetJobRequest* request,
                                   panoloc::v1::Job* response) override;
  grpc::ServerWriteReactor<panoloc::v1::PoseUpdate>* StreamResults(
      grpc::CallbackServerContext* context,
      const panoloc::v1::StreamResultsRequest* request) override;
  grpc::ServerUnaryReactor* CancelJob(grpc::CallbackServerContext* context,
                                      const panoloc::v1::CancelJobRequest* request,
                                      panoloc::v1::Job* response) override;
  grpc::ServerUnaryReactor* ListJobs(grpc::CallbackServerContext* context,
                                     const panoloc::v1::ListJobsRequest* request,
                                     panoloc::v1::ListJobsResponse* response) override;

 private:
  BatchRunner* const runner_;
  Executor* const executor_;
  const Authorizer* const auth_;  // null: no authorization
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_BATCH_SERVICE_H_
