#ifndef PANOLOC_STORAGE_SQLITE_H_
#define PANOLOC_STORAGE_SQLITE_H_

#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

struct sqlite3;
struct sqlite3_stmt;

namespace panoloc::storage {

// A thin RAII layer over the SQLite C API. Every call that can fail returns absl::Status; SQLite
// result codes map to: SQLITE_BUSY / SQLITE_LOCKED -> Unavailable, SQLITE_CONSTRAINT ->
// FailedPrecondition, SQLITE_CORRUPT / SQLITE_NOTADB -> DataLoss, SQLITE_CANTOPEN -> NotFound,
// anything else -> Internal; messages carry SQLite's own text.

struct DatabaseOptions {
  // How long a statement waits for a lock held by another connection before giving up with
  // Unavailable, milliseconds, >= 0.
  int busy_timeout_ms = 5000;
  // synchronous=FULL (true) survives a power loss after every commit; NORMAL (false) in WAL mode
  // survives a process crash but may lose the last commits on power loss. A map must last
  // months, and writes are per keyframe, so FULL.
  bool synchronous_full = true;
  // Create the file when it does not exist; otherwise opening a missing file gives NotFound.
  bool create_if_missing = true;
  // Open read-only (no writes, no migrations).
  bool read_only = false;
};

absl::Status Validate(const DatabaseOptions& options);

class Database;

// A prepared statement; finalizes in its destructor. Column and bind indices as in SQLite: bind
// parameters from 1, result columns from 0. Thread-compatible (one connection per thread).
class Statement {
 public:
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();

  absl::Status BindInt64(int index, int64_t value);
  absl::Status BindDouble(int index, double value);
  absl::Status BindText(int index, const std::string& value);
  absl::Status BindBlob(int index, std::span<const uint8_t> value);
  absl::Status BindNull(int index);

  // Advances: true when a row is available, false when done.
  absl::StatusOr<bool> Step();
  // Steps to completion (for statements that return no rows).
  absl::Status Run();
  // Resets the statement and clears its bindings, releasing any read snapshot it holds.
  void Reset();

  int64_t ColumnInt64(int column) const;
  double ColumnDouble(int column) const;
  std::string ColumnText(int column) const;
  // Valid until the next Step, Reset or column conversion of this column.
  std::span<const uint8_t> ColumnBlob(int column) const;
  bool ColumnIsNull(int column) const;

 private:
  friend class Database;
  friend class StatementRef;
  Statement(Database* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}

  Database* db_;
  sqlite3_stmt* stmt_;
  bool in_use_ = false;
};

// A cached statement on loan: resets and clears the statement when it goes out of scope, so a
// half-read SELECT never pins a WAL snapshot. Move-only.
class StatementRef {
 public:
  explicit StatementRef(Statement* statement) : statement_(statement) {}
  StatementRef(StatementRef&& other) noexcept : statement_(other.statement_) {
    other.statement_ = nullptr;
  }
  StatementRef& operator=(StatementRef&&) = delete;
  StatementRef(const StatementRef&) = delete;
  ~StatementRef();

  Statement* operator->() const { return statement_; }
  Statement& operator*() const { return *statement_; }

 private:
  Statement* statement_;
};

// One SQLite connection. Opened in WAL mode with foreign_keys=ON and the busy timeout set.
// Prepared statements are cached per connection, keyed by their SQL text. Not thread-safe: use
// one Database per thread (SQLite's own locking coordinates the connections).
class Database {
 public:
  static absl::StatusOr<std::unique_ptr<Database>> Open(const std::string& path,
                                                        const DatabaseOptions& options = {});
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;
  ~Database();

  // Runs one or more statements without results (schema, pragmas).
  absl::Status Execute(const std::string& sql);
  // The cached prepared statement for `sql`, reset, with bindings cleared. The same SQL may not
  // be borrowed twice at once (FailedPrecondition).
  absl::StatusOr<StatementRef> Prepare(const std::string& sql);

  // Convenience for single-value queries such as PRAGMA user_version.
  absl::StatusOr<int64_t> QueryInt64(const std::string& sql);
  absl::StatusOr<std::string> QueryText(const std::string& sql);

  int64_t LastInsertRowId() const;
  int Changes() const;
  bool InTransaction() const;
  const std::string& path() const { return path_; }
  sqlite3* handle() const { return db_; }

  // Maps an SQLite result code of this connection to a Status with `context`.
  absl::Status Error(int rc, const std::string& context) const;

 private:
  Database(sqlite3* db, std::string path) : db_(db), path_(std::move(path)) {}

  sqlite3* db_;
  std::string path_;
  std::map<std::string, std::unique_ptr<Statement>> cache_;
};

// BEGIN ... COMMIT; rolls back in its destructor unless committed. Move-only.
class Transaction {
 public:
  enum class Mode {
    kDeferred,   // takes locks on first access (readers)
    kImmediate,  // takes the write lock at once, so a writer never fails mid-way on a lock
  };
  static absl::StatusOr<Transaction> Begin(Database* db, Mode mode = Mode::kImmediate);
  Transaction(Transaction&& other) noexcept : db_(other.db_) { other.db_ = nullptr; }
  Transaction& operator=(Transaction&&) = delete;
  Transaction(const Transaction&) = delete;
  ~Transaction();

  absl::Status Commit();

 private:
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_;  // null once committed or rolled back
};

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_SQLITE_H_
