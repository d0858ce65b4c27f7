#ifndef PANOLOC_SERVER_AUTH_H_
#define PANOLOC_SERVER_AUTH_H_

#include <map>
#include <string>
#include <string_view>

#include <grpcpp/grpcpp.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace panoloc::server {

enum class Role : int { kReadOnly = 0, kReadWrite = 1 };

// What a call needs: reads (status, poses, map queries) or writes (maps, mode, configure).
enum class Access : int { kRead = 0, kWrite = 1 };

// Bearer-token authorization. The token file has one "TOKEN ROLE" per line, ROLE read-only or
// read-write; blank lines and lines starting with '#' are ignored; tokens are at least 16
// characters. Clients send "authorization: Bearer TOKEN". Immutable after construction;
// thread-safe.
class Authorizer {
 public:
  // InvalidArgument "line N: ..." for a malformed file.
  static absl::StatusOr<Authorizer> Parse(std::string_view text);
  // As Parse; refuses (FailedPrecondition) a symbolic link, anything but a regular file, a file
  // that group or others may read or write (mode & 077, as ssh refuses a private key), and one
  // that belongs to neither the server's user nor root. NotFound when it cannot be opened.
  static absl::StatusOr<Authorizer> ReadFile(const std::string& path);

  // Unauthenticated without a known token, PermissionDenied for a write with a read-only token.
  absl::Status Check(const grpc::CallbackServerContext& context, Access access) const;
  int num_tokens() const { return static_cast<int>(tokens_.size()); }

 private:
  std::map<std::string, Role> tokens_;
};

}  // namespace panoloc::server

#endif  // PANOLOC_SERVER_AUTH_H_
