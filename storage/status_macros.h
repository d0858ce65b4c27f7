#ifndef PANOLOC_STORAGE_STATUS_MACROS_H_
#define PANOLOC_STORAGE_STATUS_MACROS_H_

// Early returns for absl::Status and absl::StatusOr, and error annotation, inside storage/ (not
// part of its API).

#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

namespace panoloc::storage {

// `s` with "prefix: " before its message; OK stays OK.
inline absl::Status Annotate(const absl::Status& s, const std::string& prefix) {
  if (s.ok()) return s;
  return absl::Status(s.code(), absl::StrCat(prefix, ": ", s.message()));
}

}  // namespace panoloc::storage

#define PANOLOC_RETURN_IF_ERROR(expr)         \
  do {                                        \
    if (absl::Status _s = (expr); !_s.ok()) { \
      return _s;                              \
    }                                         \
  } while (false)

#define PANOLOC_CONCAT_INNER(a, b) a##b
#define PANOLOC_CONCAT(a, b) PANOLOC_CONCAT_INNER(a, b)
#define PANOLOC_ASSIGN_OR_RETURN(lhs, expr) \
  PANOLOC_ASSIGN_OR_RETURN_IMPL(lhs, expr, PANOLOC_CONCAT(statusor_, __LINE__))
#define PANOLOC_ASSIGN_OR_RETURN_IMPL(lhs, expr, var) \
  auto var = (expr);                                  \
  if (!var.ok()) return var.status();                 \
  lhs = std::move(*var)

#endif  // PANOLOC_STORAGE_STATUS_MACROS_H_
