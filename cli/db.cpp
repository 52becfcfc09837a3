// fabmap db stats|check|diff|export|import|backup: the place database without a server.

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/place_store.hpp"
#include "fabmap/store_diff.hpp"
#include "json.hpp"
#include "parameters.hpp"

namespace fabmap::cli {

namespace {

StoreOptions readOnly() {
  StoreOptions options;
  options.readOnly = true;
  return options;
}

// Every record is read once in a child process first: damaged pages are an error, not a crash.
std::unique_ptr<PlaceStore> openVerified(const std::string& path) {
  verifyReadable(path);
  return PlaceStore::open(path, readOnly());
}

std::string formatTime(std::uint64_t ns) {
  const std::time_t seconds = static_cast<std::time_t>(ns / 1000000000ull);
  return fmt::format("{:%Y-%m-%d %H:%M:%S} UTC", fmt::gmtime(seconds));
}

void printStats(const std::string& path, bool json) {
  const auto store = openVerified(path);
  const StoreStats s = store->stats();
  if (json) {
    fmt::print(
        "{{\"path\": {}, \"schema_version\": {}, \"model_id\": \"{}\", "
        "\"created_unix_ns\": {}, \"vocabulary_size\": {}, \"places\": {}, "
        "\"place_observations\": {}, \"observations\": {}, \"robots\": {}, \"file_bytes\": {}, "
        "\"used_bytes\": {}, \"transaction\": {}, \"term\": {}, \"log_index\": {}}}\n",
        jsonString(path), s.schemaVersion, formatModelId(s.modelId), s.createdNs, s.vocabularySize,
        s.places, s.placeObservations, s.observations, s.robots, s.fileBytes, s.usedBytes,
        s.transactionId, s.term, s.observations);
    return;
  }
  fmt::print("database        {}\n", path);
  fmt::print("schema version  {}\n", s.schemaVersion);
  fmt::print("model id        {} (V = {})\n", formatModelId(s.modelId), s.vocabularySize);
  fmt::print("created         {} by {}\n", formatTime(s.createdNs), s.createdBy);
  fmt::print("places          {} ({} observations folded in)\n", s.places, s.placeObservations);
  fmt::print("observations    {}\n", s.observations);
  fmt::print("replication     term {}, log index {} (entries 0 to {})\n", s.term, s.observations,
             s.observations == 0 ? std::string("none") : std::to_string(s.observations - 1));
  fmt::print("robots          {}\n", s.robots);
  store->forEachRobot([](const StoredRobot& r) {
    fmt::print("  {:<14}{} observations, last sequence {}\n", r.name, r.observations,
               r.lastSequence);
  });
  fmt::print("size            {:.1f} MiB used of a {:.1f} MiB file, transaction {}\n",
             static_cast<double>(s.usedBytes) / (1 << 20),
             static_cast<double>(s.fileBytes) / (1 << 20), s.transactionId);
}

void runCheck(const std::string& path, bool replay, const ParameterOptions& parameters) {
  CheckReport report = checkInChildProcess(path, true);
  if (replay && report.ok()) {
    const auto store = PlaceStore::open(path, readOnly());
    const CheckReport replayed = replayStore(*store, parameters.applyTo(store->model().parameters));
    report.problems = replayed.problems;
    if (report.ok())
      fmt::print("replay: {} observations give the stored decisions and places\n",
                 replayed.counts.observations);
  }
  for (const auto& problem : report.problems) fmt::print("problem: {}\n", problem);
  if (!report.ok()) {
    throw Error(fmt::format("database '{}' failed its check: {} problem(s){}", path,
                            report.problems.size(),
                            report.problems.size() >= 100 ? " (first 100 shown)" : ""));
  }
  fmt::print(
      "ok: {} places, {} observations, {} robots; every place equals the fold of its "
      "observations\n",
      report.counts.places, report.counts.observations, report.counts.robots);
}

}  // namespace

void addDbCommand(CLI::App& app) {
  auto* db = app.add_subcommand("db", "inspect, check, export, import or back up a place database");
  db->require_subcommand(1);

  auto path = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  auto* stats = db->add_subcommand("stats", "what the database holds");
  stats->add_option("DB", *path, "database folder")->required();
  stats->add_flag("--json", *json, "one JSON object");
  stats->callback([path, json] { printStats(*path, *json); });

  auto* check = db->add_subcommand(
      "check", "parse every record and cross-check them (exit status 1 on any problem)");
  check->add_option("DB", *path, "database folder")->required();
  auto replay = std::make_shared<bool>(false);
  auto parameters = std::make_shared<ParameterOptions>();
  check->add_flag("--replay", *replay,
                  "also re-run every observation in history order through a fresh filter (with "
                  "the model's parameters and the options below) and compare the decisions");
  parameters->addTo(*check);
  check->callback([path, replay, parameters] { runCheck(*path, *replay, *parameters); });

  auto other = std::make_shared<std::string>();
  auto* diff = db->add_subcommand(
      "diff", "compare two databases record by record (exit status 1 when they differ)");
  diff->add_option("A", *path, "database folder")->required();
  diff->add_option("B", *other, "database folder")->required();
  diff->callback([path, other] {
    const auto a = openVerified(*path);
    const auto b = openVerified(*other);
    const StoreDiff d = diffStores(*a, *b);
    for (const auto& line : d.differences) fmt::print("differs: {}\n", line);
    if (!d.equal())
      throw Error(fmt::format("'{}' and '{}' differ in {} record(s){}", *path, *other, d.count,
                              d.count > d.differences.size() ? " (first ones shown)" : ""));
    fmt::print("equal: {} places, {} observations, {} robots (terms {} and {})\n", d.a.places,
               d.a.observations, d.a.robots, a->term(), b->term());
  });

  auto file = std::make_shared<std::string>();
  auto format = std::make_shared<std::string>("binary");
  auto* exp = db->add_subcommand("export", "write every record to a portable file");
  exp->add_option("DB", *path, "database folder")->required();
  exp->add_option("FILE", *file, "export file to write")->required();
  exp->add_option("--format", *format, "binary (what import reads) or jsonl (for people and jq)")
      ->capture_default_str()
      ->check(CLI::IsMember({"binary", "jsonl"}));
  exp->callback([path, file, format] {
    const auto store = openVerified(*path);
    const RecordCounts n = exportStore(*store, *file, parseExportFormat(*format));
    spdlog::info("exported {} places, {} observations, {} robots to '{}'", n.places, n.observations,
                 n.robots, *file);
  });

  auto* imp = db->add_subcommand("import", "build a new database from an export file");
  imp->add_option("FILE", *file, "binary export file")->required();
  imp->add_option("DB", *path, "database folder to create (must not hold a database)")->required();
  imp->callback([path, file] {
    const RecordCounts n = importStore(*file, *path);
    spdlog::info("imported {} places, {} observations, {} robots into '{}' (checked)", n.places,
                 n.observations, n.robots, *path);
  });

  auto maxFeatures = std::make_shared<std::uint32_t>(1500);
  auto* upgrade = db->add_subcommand(
      "upgrade", "take a database of an older schema to this build's, in place (one transaction)");
  upgrade->add_option("DB", *path, "database folder")->required();
  upgrade
      ->add_option("--max-features", *maxFeatures,
                   "schema 1: the feature count its images were quantized with (1500: what "
                   "every command used then, whatever the training used)")
      ->capture_default_str();
  // No child-process read first (verifyReadable opens the database, which refuses an older
  // schema by design): the upgrade reads and writes the meta records only, and checks them.
  upgrade->callback([path, maxFeatures] {
    spdlog::info("{}", PlaceStore::upgrade(*path, *maxFeatures));
    spdlog::info("check it with: fabmap db check {}", *path);
  });

  auto target = std::make_shared<std::string>();
  auto* backup =
      db->add_subcommand("backup", "consistent hot copy (safe while a server writes), compacted");
  backup->add_option("DB", *path, "database folder")->required();
  backup->add_option("FOLDER", *target, "empty or new folder for the copy")->required();
  backup->callback([path, target] {
    const auto store = openVerified(*path);
    store->backup(*target);
    spdlog::info("backed up '{}' to '{}'", *path, *target);
  });
}

}  // namespace fabmap::cli
