#include "server/auth.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace panoloc::server {
namespace {

constexpr size_t kMinTokenLength = 16;
constexpr size_t kMaxTokenFileBytes = 1 << 20;

// Compares in time independent of where the strings differ.
bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

absl::StatusOr<Authorizer> Authorizer::Parse(std::string_view text) {
  Authorizer out;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(absl::string_view(text.data(), text.size()), '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || absl::StartsWith(line, "#")) continue;
    std::vector<std::string> fields = absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat("line ", line_number, ": want TOKEN ROLE"));
    }
    if (fields[0].size() < kMinTokenLength) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": tokens need at least ", kMinTokenLength,
                       " characters"));
    }
    Role role;
    if (fields[1] == "read-only") {
      role = Role::kReadOnly;
    } else if (fields[1] == "read-write") {
      role = Role::kReadWrite;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": role must be read-only or read-write"));
    }
    out.tokens_[fields[0]] = role;
  }
  if (out.tokens_.empty()) return absl::InvalidArgumentError("the token file has no tokens");
  return out;
}

absl::StatusOr<Authorizer> Authorizer::ReadFile(const std::string& path) {
  // Issue 18, item 7h: as ssh does with a private key, the secret must be the server's own. The
  // checks are made on the opened file (fstat), so that it cannot be swapped between them.
  struct stat link = {};
  if (lstat(path.c_str(), &link) == 0 && S_ISLNK(link.st_mode)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "token file ", path,
        " is a symbolic link; give the file itself (whoever can change the link can let other "
        "tokens in)"));
  }
  const int fd = open(path.c_str(), O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
  if (fd < 0) {
    const int error = errno;
    if (error == ELOOP) {
      return absl::FailedPreconditionError(
          absl::StrCat("token file ", path, " is a symbolic link; give the file itself"));
    }
    return absl::NotFoundError(
        absl::StrCat("cannot read token file ", path, ": ", std::strerror(error)));
  }
  struct stat st = {};
  std::string text;
  absl::Status checked = absl::OkStatus();
  if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    checked = absl::FailedPreconditionError(
        absl::StrCat("token file ", path, " is not a regular file"));
  } else if ((st.st_mode & 077) != 0) {
    checked = absl::FailedPreconditionError(absl::StrFormat(
        "token file %s: permissions %04o are too open (group or others may read or change the "
        "tokens); chmod 600 %s",
        path, st.st_mode & 07777, path));
  } else if (st.st_uid != geteuid() && st.st_uid != 0) {
    checked = absl::FailedPreconditionError(absl::StrCat(
        "token file ", path, " belongs to uid ", st.st_uid, ", not to the server's user (uid ",
        geteuid(), ") or root"));
  } else {
    char buffer[4096];
    for (ssize_t n; (n = read(fd, buffer, sizeof(buffer))) != 0;) {
      if (n < 0) {
        if (errno == EINTR) continue;
        checked = absl::UnavailableError(
            absl::StrCat("cannot read token file ", path, ": ", std::strerror(errno)));
        break;
      }
      text.append(buffer, static_cast<size_t>(n));
      if (text.size() > kMaxTokenFileBytes) {
        checked = absl::InvalidArgumentError(
            absl::StrCat(path, ": more than ", kMaxTokenFileBytes, " bytes"));
        break;
      }
    }
  }
  close(fd);
  if (!checked.ok()) return checked;
  absl::StatusOr<Authorizer> out = Parse(text);
  if (!out.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", out.status().message()));
  return out;
}

absl::Status Authorizer::Check(const grpc::CallbackServerContext& context, Access access) const {
  const auto& metadata = context.client_metadata();
  auto it = metadata.find("authorization");
  if (it == metadata.end()) return absl::UnauthenticatedError("authorization: bearer token required");
  const std::string_view value(it->second.data(), it->second.size());
  constexpr std::string_view kBearer = "Bearer ";
  if (value.substr(0, kBearer.size()) != kBearer) {
    return absl::UnauthenticatedError("authorization: expected 'Bearer TOKEN'");
  }
  const std::string_view token = value.substr(kBearer.size());
  const Role* role = nullptr;
  for (const auto& [known, known_role] : tokens_) {
    if (ConstantTimeEquals(known, token)) role = &known_role;
  }
  if (role == nullptr) return absl::UnauthenticatedError("authorization: unknown token");
  if (access == Access::kWrite && *role != Role::kReadWrite) {
    return absl::PermissionDeniedError("this call needs a read-write token");
  }
  return absl::OkStatus();
}

}  // namespace panoloc::server
