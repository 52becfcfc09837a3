// Export and import of a place database (file layout in idl/store.proto).

#include <fmt/format.h>
#include <google/protobuf/util/json_util.h>
#include <cstring>
#include <fstream>

#include "fabmap/place_store.hpp"
#include "records.hpp"

namespace fabmap {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'F', 'A', 'B', 'M', 'A', 'P', 'E', 'X'};
constexpr std::uint32_t kExportVersion = 1;

void putLE(std::string& out, std::uint64_t value, int bytes) {
  for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xff));
}

std::uint64_t getLE(const char* in, int bytes) {
  std::uint64_t value = 0;
  for (int i = bytes - 1; i >= 0; --i) value = (value << 8) | static_cast<unsigned char>(in[i]);
  return value;
}

class RecordWriter {
 public:
  RecordWriter(const fs::path& file, ExportFormat format) : format_(format), file_(file) {
    out_.open(file, std::ios::binary | std::ios::trunc);
    if (!out_) throw Error(fmt::format("cannot write export file '{}'", file.string()));
    if (format_ == ExportFormat::Binary) {
      std::string header(kMagic, sizeof kMagic);
      putLE(header, kExportVersion, 4);
      out_.write(header.data(), static_cast<std::streamsize>(header.size()));
    }
  }

  void write(const proto::ExportRecord& record) {
    std::string bytes;
    if (format_ == ExportFormat::JsonLines) {
      google::protobuf::util::JsonPrintOptions options;
      options.preserve_proto_field_names = true;
      if (!google::protobuf::util::MessageToJsonString(record, &bytes, options).ok())
        throw Error("cannot format a record as JSON");
      bytes.push_back('\n');
    } else {
      std::string payload;
      if (!record.SerializeToString(&payload)) throw Error("cannot serialize a record");
      putLE(bytes, payload.size(), 4);
      putLE(bytes, fnv1a64(payload.data(), payload.size()), 8);
      bytes += payload;
    }
    out_.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }

  void close() {
    out_.flush();
    if (!out_) throw Error(fmt::format("failed writing export file '{}'", file_.string()));
  }

 private:
  ExportFormat format_;
  fs::path file_;
  std::ofstream out_;
};

}  // namespace

ExportFormat parseExportFormat(const std::string& name) {
  if (name == "binary") return ExportFormat::Binary;
  if (name == "jsonl") return ExportFormat::JsonLines;
  throw Error(fmt::format("unknown export format '{}' (expected binary or jsonl)", name));
}

RecordCounts exportStore(const PlaceStore& store, const fs::path& file, ExportFormat format) {
  RecordWriter writer(file, format);
  RecordCounts counts;
  {
    proto::ExportRecord r;
    const StoreStats s = store.stats();
    auto* info = r.mutable_info();
    info->set_schema_version(s.schemaVersion);
    info->set_model_id(s.modelId);
    info->set_created_unix_ns(s.createdNs);
    info->set_created_by(s.createdBy);
    writer.write(r);
    proto::ExportRecord m;
    m.set_model(serializeModel(store.model()));
    writer.write(m);
  }
  // One snapshot: consistent even while a server writes.
  proto::ExportRecord r;
  store.forEachRecord(
      [&](const StoredPlace& p) {
        *r.mutable_place() = records::toProto(p);
        writer.write(r);
        ++counts.places;
      },
      [&](const StoredObservation& o) {
        *r.mutable_observation() = records::toProto(o);
        writer.write(r);
        ++counts.observations;
      },
      [&](const StoredRobot& robot) {
        *r.mutable_robot() = records::toProto(robot);
        writer.write(r);
        ++counts.robots;
      });
  auto* trailer = r.mutable_trailer();
  trailer->set_places(counts.places);
  trailer->set_observations(counts.observations);
  trailer->set_robots(counts.robots);
  writer.write(r);
  writer.close();
  return counts;
}

RecordCounts importStore(const fs::path& file, const fs::path& folder,
                         const StoreOptions& options) {
  const std::string where = fmt::format("export file '{}'", file.string());
  std::ifstream in(file, std::ios::binary);
  if (!in) throw Error(fmt::format("cannot open {}", where));
  char header[12];
  if (!in.read(header, sizeof header) || std::memcmp(header, kMagic, sizeof kMagic) != 0)
    throw Error(fmt::format("{} is not a binary fabmap export (no FABMAPEX header)", where));
  if (getLE(header + 8, 4) != kExportVersion)
    throw Error(fmt::format("{} has export version {}; this build reads {}", where,
                            getLE(header + 8, 4), kExportVersion));
  std::error_code ec;
  const std::uint64_t fileBytes = std::filesystem::file_size(file, ec);
  std::size_t index = 0;
  auto next = [&](proto::ExportRecord& record) {
    char head[12];
    if (!in.read(head, sizeof head))
      throw Error(fmt::format("{} is truncated after record {} (no trailer)", where, index));
    const std::size_t length = getLE(head, 4);
    const auto position = static_cast<std::uint64_t>(in.tellg());
    if (length > fileBytes - std::min(fileBytes, position))
      throw Error(fmt::format("{} is truncated in record {} ({} bytes announced, {} left)", where,
                              index + 1, length, fileBytes - std::min(fileBytes, position)));
    std::string payload(length, '\0');
    if (!in.read(payload.data(), static_cast<std::streamsize>(length)))
      throw Error(fmt::format("{} is truncated in record {}", where, index + 1));
    if (fnv1a64(payload.data(), payload.size()) != getLE(head + 4, 8))
      throw Error(fmt::format("{}: record {} is damaged (checksum mismatch)", where, index + 1));
    if (!record.ParseFromString(payload))
      throw Error(fmt::format("{}: record {} does not parse", where, index + 1));
    ++index;
  };
  proto::ExportRecord info, model;
  next(info);
  next(model);
  if (!info.has_info() || !model.has_model())
    throw Error(fmt::format("{} does not start with the info and model records", where));
  if (info.info().schema_version() > kStoreSchemaVersion)
    throw Error(fmt::format("{} has schema version {}, newer than this build's {}", where,
                            info.info().schema_version(), kStoreSchemaVersion));
  const Model m = parseModel(model.model(), fmt::format("model in {}", where));
  if (modelId(m) != info.info().model_id())
    throw Error(fmt::format("{}: the model does not match the model id of its info record", where));

  // Everything is read and validated before the new database is made.
  RecordCounts counts;
  const std::uint32_t v = m.vocabularySize();
  std::vector<StoredObservation> observations;
  std::vector<StoredPlace> places;
  std::vector<StoredRobot> robots;
  proto::ExportRecord r;
  for (;;) {
    next(r);
    const std::string what = fmt::format("{} record {}", where, index);
    if (r.has_place()) {
      places.push_back(records::fromProto(r.place(), v, what));
    } else if (r.has_observation()) {
      observations.push_back(records::fromProto(r.observation(), v, what));
    } else if (r.has_robot()) {
      robots.push_back(records::fromProto(r.robot(), what));
    } else if (r.has_trailer()) {
      counts = {places.size(), observations.size(), robots.size()};
      if (r.trailer().places() != counts.places ||
          r.trailer().observations() != counts.observations ||
          r.trailer().robots() != counts.robots)
        throw Error(fmt::format("{}: the trailer's counts differ from the records read", where));
      break;
    } else {
      throw Error(fmt::format("{}: unexpected record", what));
    }
  }
  if (PlaceStore::exists(folder))
    throw StoreError(fmt::format("'{}' already holds a place database", folder.string()));
  try {
    auto store = PlaceStore::create(folder, m, options);
    store->importRecords(places, observations, robots);
    const CheckReport report = store->check();
    if (!report.ok())
      throw Error(fmt::format("{}: the imported database does not pass its check: {}", where,
                              report.problems.front()));
  } catch (...) {
    // Leave no half-imported database behind to be mistaken for a good one.
    std::error_code ec;
    fs::remove(folder / "data.mdb", ec);
    fs::remove(folder / "lock.mdb", ec);
    throw;
  }
  return counts;
}

}  // namespace fabmap
