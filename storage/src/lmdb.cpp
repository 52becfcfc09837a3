#include "fabmap/lmdb.hpp"

#include <fmt/format.h>

namespace fabmap::lmdb {

LmdbError::LmdbError(const std::string& what, int code) : Error(what), code_(code) {}

void check(int rc, const std::string& what) {
  if (rc != MDB_SUCCESS) throw LmdbError(fmt::format("{}: {}", what, mdb_strerror(rc)), rc);
}

Env::Env(const std::filesystem::path& folder, const EnvOptions& options) {
  check(mdb_env_create(&env_), "cannot create an LMDB environment");
  try {
    check(mdb_env_set_maxdbs(env_, options.maxDatabases), "mdb_env_set_maxdbs");
    check(mdb_env_set_mapsize(env_, options.mapSize), "mdb_env_set_mapsize");
    // A robot fleet's server and the `fabmap db` tools may read at the same time.
    check(mdb_env_set_maxreaders(env_, 126), "mdb_env_set_maxreaders");
    unsigned flags = MDB_NOTLS;
    if (options.readOnly) flags |= MDB_RDONLY;
    if (options.noMetaSync) flags |= MDB_NOMETASYNC;
    check(mdb_env_open(env_, folder.c_str(), flags, 0644),
          fmt::format("cannot open the database in '{}'", folder.string()));
    // Reader slots of processes that died (a crash, SIGKILL) would pin old pages forever.
    int dead = 0;
    check(mdb_reader_check(env_, &dead), "mdb_reader_check");
  } catch (...) {
    mdb_env_close(env_);
    throw;
  }
}

Env::~Env() {
  if (env_ != nullptr) mdb_env_close(env_);
}

void Env::sync(bool force) {
  check(mdb_env_sync(env_, force ? 1 : 0), "cannot sync the database");
}

void Env::copyTo(const std::filesystem::path& folder) const {
  check(mdb_env_copy2(env_, folder.c_str(), MDB_CP_COMPACT),
        fmt::format("cannot copy the database to '{}'", folder.string()));
}

MDB_envinfo Env::info() const {
  MDB_envinfo info{};
  check(mdb_env_info(env_, &info), "mdb_env_info");
  return info;
}

MDB_stat Env::stat() const {
  MDB_stat stat{};
  check(mdb_env_stat(env_, &stat), "mdb_env_stat");
  return stat;
}

Txn::Txn(const Env& env, bool readOnly) {
  check(mdb_txn_begin(env.get(), nullptr, readOnly ? MDB_RDONLY : 0, &txn_),
        readOnly ? "cannot begin a read transaction" : "cannot begin a write transaction");
}

Txn::~Txn() {
  if (txn_ != nullptr) mdb_txn_abort(txn_);
}

void Txn::commit() {
  MDB_txn* txn = txn_;
  txn_ = nullptr;  // mdb_txn_commit frees the transaction even when it fails
  check(mdb_txn_commit(txn), "cannot commit to the database");
}

void Txn::abort() {
  if (txn_ != nullptr) mdb_txn_abort(txn_);
  txn_ = nullptr;
}

MDB_dbi Txn::open(const char* name, bool create) {
  MDB_dbi dbi = 0;
  check(mdb_dbi_open(txn_, name, create ? MDB_CREATE : 0, &dbi),
        fmt::format("cannot open the '{}' table", name));
  return dbi;
}

std::optional<std::string_view> Txn::get(MDB_dbi dbi, std::string_view key) const {
  MDB_val k{key.size(), const_cast<char*>(key.data())};
  MDB_val v{};
  const int rc = mdb_get(txn_, dbi, &k, &v);
  if (rc == MDB_NOTFOUND) return std::nullopt;
  check(rc, "cannot read from the database");
  return std::string_view(static_cast<const char*>(v.mv_data), v.mv_size);
}

void Txn::put(MDB_dbi dbi, std::string_view key, std::string_view value) {
  MDB_val k{key.size(), const_cast<char*>(key.data())};
  MDB_val v{value.size(), const_cast<char*>(value.data())};
  check(mdb_put(txn_, dbi, &k, &v, 0), "cannot write to the database");
}

std::size_t Txn::entries(MDB_dbi dbi) const {
  MDB_stat stat{};
  check(mdb_stat(txn_, dbi, &stat), "mdb_stat");
  return stat.ms_entries;
}

Cursor::Cursor(const Txn& txn, MDB_dbi dbi) {
  check(mdb_cursor_open(txn.get(), dbi, &cursor_), "cannot open a cursor");
  step(MDB_FIRST);
}

Cursor::~Cursor() {
  if (cursor_ != nullptr) mdb_cursor_close(cursor_);
}

void Cursor::step(MDB_cursor_op op) {
  const int rc = mdb_cursor_get(cursor_, &key_, &value_, op);
  if (rc == MDB_NOTFOUND) {
    valid_ = false;
    return;
  }
  check(rc, "cannot read the database");
  valid_ = true;
}

void Cursor::next() {
  step(MDB_NEXT);
}

void Cursor::seek(std::string_view key) {
  key_ = MDB_val{key.size(), const_cast<char*>(key.data())};
  step(MDB_SET_RANGE);
}

}  // namespace fabmap::lmdb
