#pragma once
// Thin RAII wrappers over the LMDB C API (liblmdb): an environment, a transaction, a cursor.
// Every failing call throws LmdbError naming the operation and LMDB's message.

#include <lmdb.h>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include "fabmap/types.hpp"

namespace fabmap::lmdb {

class LmdbError : public Error {
 public:
  LmdbError(const std::string& what, int code);
  int code() const { return code_; }

 private:
  int code_;
};

// Throws LmdbError("<what>: <mdb_strerror>") when rc != MDB_SUCCESS.
void check(int rc, const std::string& what);

struct EnvOptions {
  bool readOnly = false;
  // MDB_NOMETASYNC: a commit flushes its data pages but not the meta page (see PlaceStore).
  bool noMetaSync = false;
  std::size_t mapSize = std::size_t{1} << 36;  // address space reserved: 64 GiB
  unsigned maxDatabases = 8;
};

class Env {
 public:
  // `folder` must exist; LMDB keeps data.mdb and lock.mdb in it.
  Env(const std::filesystem::path& folder, const EnvOptions& options);
  ~Env();
  Env(const Env&) = delete;
  Env& operator=(const Env&) = delete;

  MDB_env* get() const { return env_; }
  void sync(bool force = true);
  // A consistent copy of the whole database into the (existing, empty) folder, compacted;
  // safe while writers are running (it is one read transaction).
  void copyTo(const std::filesystem::path& folder) const;
  MDB_envinfo info() const;
  MDB_stat stat() const;

 private:
  MDB_env* env_ = nullptr;
};

class Txn {
 public:
  Txn(const Env& env, bool readOnly);
  ~Txn();  // aborts when neither committed nor aborted
  Txn(const Txn&) = delete;
  Txn& operator=(const Txn&) = delete;

  MDB_txn* get() const { return txn_; }
  void commit();
  void abort();

  // Opens (with create, in a write transaction) a named database.
  MDB_dbi open(const char* name, bool create);
  std::optional<std::string_view> get(MDB_dbi dbi, std::string_view key) const;
  void put(MDB_dbi dbi, std::string_view key, std::string_view value);
  std::size_t entries(MDB_dbi dbi) const;

 private:
  MDB_txn* txn_ = nullptr;
};

// Iterates a database in key order: `for (Cursor c(txn, dbi); c.valid(); c.next())`.
class Cursor {
 public:
  Cursor(const Txn& txn, MDB_dbi dbi);
  ~Cursor();
  Cursor(const Cursor&) = delete;
  Cursor& operator=(const Cursor&) = delete;

  bool valid() const { return valid_; }
  void next();
  // Positions at the first key >= `key`.
  void seek(std::string_view key);
  std::string_view key() const { return {static_cast<const char*>(key_.mv_data), key_.mv_size}; }
  std::string_view value() const {
    return {static_cast<const char*>(value_.mv_data), value_.mv_size};
  }

 private:
  void step(MDB_cursor_op op);
  MDB_cursor* cursor_ = nullptr;
  MDB_val key_{}, value_{};
  bool valid_ = false;
};

}  // namespace fabmap::lmdb
