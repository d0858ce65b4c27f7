#ifndef PANOLOC_SERVER_SERVICE_UTIL_H_
#define PANOLOC_SERVER_SERVICE_UTIL_H_

// Building blocks of the callback-API handlers (services.cc, batch_service.cc); not an API.

#include <grpcpp/grpcpp.h>

#include <functional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "server/auth.h"
#include "server/conversions.h"
#include "server/executor.h"

namespace panoloc::server::internal {

inline absl::Status Invalid(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", what));
}

inline absl::Status Authorize(const Authorizer* auth, grpc::CallbackServerContext* context,
                              Access access) {
  return auth == nullptr ? absl::OkStatus() : auth->Check(*context, access);
}

// Finishes a unary call at once (a validation failure).
inline grpc::ServerUnaryReactor* Reject(grpc::CallbackServerContext* context,
                                        const absl::Status& status) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

// Runs `work` (which calls the backend and fills the response) on the executor and finishes the
// call from there, so that the reaction returns at once.
inline grpc::ServerUnaryReactor* Defer(grpc::CallbackServerContext* context, Executor* executor,
                                       std::function<absl::Status()> work) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  const bool scheduled = executor->Schedule([context, reactor, work = std::move(work)] {
    if (context->IsCancelled()) {
      reactor->Finish(ToGrpcStatus(absl::CancelledError("cancelled or deadline exceeded")));
      return;
    }
    reactor->Finish(ToGrpcStatus(work()));
  });
  if (!scheduled) reactor->Finish(ToGrpcStatus(absl::UnavailableError("server shutting down")));
  return reactor;
}

// A writer that only finishes (a stream request that failed validation).
template <typename Message>
class FailedWriter final : public grpc::ServerWriteReactor<Message> {
 public:
  explicit FailedWriter(const absl::Status& status) { this->Finish(ToGrpcStatus(status)); }
  void OnDone() override { delete this; }
};

// A reader that only finishes (a client stream refused before reading).
template <typename Message>
class FailedReader final : public grpc::ServerReadReactor<Message> {
 public:
  explicit FailedReader(const absl::Status& status) { this->Finish(ToGrpcStatus(status)); }
  void OnDone() override { delete this; }
};

}  // namespace panoloc::server::internal

#endif  // PANOLOC_SERVER_SERVICE_UTIL_H_
