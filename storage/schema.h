#ifndef PANOLOC_STORAGE_SCHEMA_H_
#define PANOLOC_STORAGE_SCHEMA_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "storage/sqlite.h"

namespace panoloc::storage {

// The schema of a panoloc database file, shared by MapStore and JobStore (one file holds both).
// Version 1: the maps (see map_store.h). Version 2 adds the batch jobs (see job_store.h).
// Version 3 adds the job counters n_predicted and n_ambiguous (in place: ALTER TABLE).
// Version 4 adds an edge's measured displacement. Version 5 adds a map's revision and the
// nodes' global poses with the revision they were computed for (in place: ALTER TABLE).
inline constexpr int kStoreSchemaVersion = 5;
// PRAGMA application_id of a panoloc file: "PLOC".
inline constexpr int64_t kStoreApplicationId = 0x504C4F43;

// Opens (creating if allowed) a panoloc database and migrates it to kStoreSchemaVersion: ordered
// migrations keyed on PRAGMA user_version, each in its own transaction, safe when several
// processes open the same file at once. FailedPrecondition for a file of another application or
// one newer than this build.
absl::StatusOr<std::unique_ptr<Database>> OpenStoreDatabase(const std::string& path,
                                                            const DatabaseOptions& options = {});

// Tests of the migrations only: opens the file and migrates it no further than `version`
// (in [0, kStoreSchemaVersion]), so that a test can make a file as an older build left it.
// InvalidArgument for a version out of range, else as OpenStoreDatabase.
absl::StatusOr<std::unique_ptr<Database>> OpenStoreDatabaseAtVersionForTesting(
    const std::string& path, int version, const DatabaseOptions& options = {});

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_SCHEMA_H_
