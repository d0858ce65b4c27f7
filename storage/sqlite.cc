#include "storage/sqlite.h"

#include <sqlite3.h>

#include <utility>

#include "absl/strings/str_cat.h"

namespace panoloc::storage {
namespace {

absl::Status FromCode(int rc, const std::string& message) {
  switch (rc & 0xff) {
    case SQLITE_OK:
    case SQLITE_DONE:
    case SQLITE_ROW:
      return absl::OkStatus();
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::UnavailableError(message);
    case SQLITE_CONSTRAINT:
      return absl::FailedPreconditionError(message);
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::DataLossError(message);
    case SQLITE_CANTOPEN:
      return absl::NotFoundError(message);
    case SQLITE_READONLY:
      return absl::FailedPreconditionError(message);
    default:
      return absl::InternalError(message);
  }
}

}  // namespace

absl::Status Validate(const DatabaseOptions& options) {
  if (options.busy_timeout_ms < 0) {
    return absl::InvalidArgumentError("busy_timeout_ms must be >= 0");
  }
  return absl::OkStatus();
}

// --- Statement ---

Statement::~Statement() { sqlite3_finalize(stmt_); }

absl::Status Statement::BindInt64(int index, int64_t value) {
  return db_->Error(sqlite3_bind_int64(stmt_, index, value), "bind");
}

absl::Status Statement::BindDouble(int index, double value) {
  return db_->Error(sqlite3_bind_double(stmt_, index, value), "bind");
}

absl::Status Statement::BindText(int index, const std::string& value) {
  return db_->Error(
      sqlite3_bind_text64(stmt_, index, value.data(), value.size(), SQLITE_TRANSIENT, SQLITE_UTF8),
      "bind");
}

absl::Status Statement::BindBlob(int index, std::span<const uint8_t> value) {
  // A zero-length blob must still be a blob, not NULL: sqlite3_bind_blob with a null pointer
  // binds NULL.
  static const uint8_t kEmpty = 0;
  const void* data = value.empty() ? &kEmpty : value.data();
  return db_->Error(sqlite3_bind_blob64(stmt_, index, data, value.size(), SQLITE_TRANSIENT),
                    "bind");
}

absl::Status Statement::BindNull(int index) {
  return db_->Error(sqlite3_bind_null(stmt_, index), "bind");
}

absl::StatusOr<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return db_->Error(rc, sqlite3_sql(stmt_));
}

absl::Status Statement::Run() {
  while (true) {
    absl::StatusOr<bool> row = Step();
    if (!row.ok()) return row.status();
    if (!*row) return absl::OkStatus();
  }
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

int64_t Statement::ColumnInt64(int column) const { return sqlite3_column_int64(stmt_, column); }

double Statement::ColumnDouble(int column) const { return sqlite3_column_double(stmt_, column); }

std::string Statement::ColumnText(int column) const {
  const unsigned char* text = sqlite3_column_text(stmt_, column);
  const int size = sqlite3_column_bytes(stmt_, column);
  return text == nullptr ? std::string() : std::string(reinterpret_cast<const char*>(text), size);
}

std::span<const uint8_t> Statement::ColumnBlob(int column) const {
  const void* data = sqlite3_column_blob(stmt_, column);
  const int size = sqlite3_column_bytes(stmt_, column);
  if (data == nullptr || size <= 0) return {};
  return {static_cast<const uint8_t*>(data), static_cast<size_t>(size)};
}

bool Statement::ColumnIsNull(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}

StatementRef::~StatementRef() {
  if (statement_ != nullptr) {
    statement_->Reset();
    statement_->in_use_ = false;
  }
}

// --- Database ---

absl::StatusOr<std::unique_ptr<Database>> Database::Open(const std::string& path,
                                                         const DatabaseOptions& options) {
  if (absl::Status s = Validate(options); !s.ok()) return s;
  // NOMUTEX: a connection is used by one thread at a time (one connection per thread).
  int flags = SQLITE_OPEN_NOMUTEX;
  if (options.read_only) {
    flags |= SQLITE_OPEN_READONLY;
  } else {
    flags |= SQLITE_OPEN_READWRITE;
    if (options.create_if_missing) flags |= SQLITE_OPEN_CREATE;
  }
  sqlite3* handle = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &handle, flags, nullptr);
  if (rc != SQLITE_OK) {
    const std::string message =
        absl::StrCat("cannot open ", path, ": ",
                     handle != nullptr ? sqlite3_errmsg(handle) : sqlite3_errstr(rc));
    sqlite3_close(handle);
    return FromCode(rc, message);
  }
  std::unique_ptr<Database> db(new Database(handle, path));
  sqlite3_extended_result_codes(handle, 1);
  sqlite3_busy_timeout(handle, options.busy_timeout_ms);
  if (!options.read_only) {
    absl::StatusOr<std::string> mode = db->QueryText("PRAGMA journal_mode=WAL");
    if (!mode.ok()) return mode.status();
    if (*mode != "wal") {
      return absl::FailedPreconditionError(
          absl::StrCat(path, ": cannot enable WAL (journal_mode is ", *mode, ")"));
    }
  }
  if (absl::Status s = db->Execute(absl::StrCat("PRAGMA foreign_keys=ON; PRAGMA synchronous=",
                                                options.synchronous_full ? "FULL" : "NORMAL", ";"));
      !s.ok()) {
    return s;
  }
  return db;
}

Database::~Database() {
  cache_.clear();  // finalize every statement before closing
  sqlite3_close(db_);
}

absl::Status Database::Error(int rc, const std::string& context) const {
  if (rc == SQLITE_OK || rc == SQLITE_DONE || rc == SQLITE_ROW) return absl::OkStatus();
  return FromCode(rc, absl::StrCat(path_, ": ", context, ": ", sqlite3_errmsg(db_), " (",
                                   sqlite3_errstr(rc), ")"));
}

absl::Status Database::Execute(const std::string& sql) {
  char* message = nullptr;
  const int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message);
  if (rc == SQLITE_OK) return absl::OkStatus();
  const std::string text = message != nullptr ? message : sqlite3_errstr(rc);
  sqlite3_free(message);
  return FromCode(rc, absl::StrCat(path_, ": ", text, " in: ", sql.substr(0, 200)));
}

absl::StatusOr<StatementRef> Database::Prepare(const std::string& sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    sqlite3_stmt* stmt = nullptr;
    const int rc = sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()),
                                      SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
    if (rc != SQLITE_OK) {
      sqlite3_finalize(stmt);
      return Error(rc, absl::StrCat("prepare ", sql));
    }
    it = cache_.emplace(sql, std::unique_ptr<Statement>(new Statement(this, stmt))).first;
  }
  Statement* statement = it->second.get();
  if (statement->in_use_) {
    return absl::FailedPreconditionError(absl::StrCat("statement already in use: ", sql));
  }
  statement->Reset();
  statement->in_use_ = true;
  return StatementRef(statement);
}

absl::StatusOr<int64_t> Database::QueryInt64(const std::string& sql) {
  absl::StatusOr<StatementRef> stmt = Prepare(sql);
  if (!stmt.ok()) return stmt.status();
  absl::StatusOr<bool> row = (*stmt)->Step();
  if (!row.ok()) return row.status();
  if (!*row) return absl::NotFoundError(absl::StrCat("no row from: ", sql));
  return (*stmt)->ColumnInt64(0);
}

absl::StatusOr<std::string> Database::QueryText(const std::string& sql) {
  absl::StatusOr<StatementRef> stmt = Prepare(sql);
  if (!stmt.ok()) return stmt.status();
  absl::StatusOr<bool> row = (*stmt)->Step();
  if (!row.ok()) return row.status();
  if (!*row) return absl::NotFoundError(absl::StrCat("no row from: ", sql));
  return (*stmt)->ColumnText(0);
}

int64_t Database::LastInsertRowId() const { return sqlite3_last_insert_rowid(db_); }

int Database::Changes() const { return sqlite3_changes(db_); }

bool Database::InTransaction() const { return sqlite3_get_autocommit(db_) == 0; }

// --- Transaction ---

absl::StatusOr<Transaction> Transaction::Begin(Database* db, Mode mode) {
  if (absl::Status s = db->Execute(mode == Mode::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN");
      !s.ok()) {
    return s;
  }
  return Transaction(db);
}

Transaction::~Transaction() {
  if (db_ != nullptr && db_->InTransaction()) {
    // Best effort; a failed rollback leaves the transaction to be rolled back on close.
    db_->Execute("ROLLBACK").IgnoreError();
  }
}

absl::Status Transaction::Commit() {
  if (db_ == nullptr) return absl::FailedPreconditionError("transaction already finished");
  absl::Status s = db_->Execute("COMMIT");
  if (s.ok()) db_ = nullptr;
  return s;
}

}  // namespace panoloc::storage
