// fabmap stream: one robot streaming a sequence to the map server over DDS.
// Observation k of the sequence is sent as sequence number k, so streaming the same sequence
// again (after a crash of the robot or of the server) resumes it: the server answers what it
// already stored with the stored replies.

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <thread>

#include "commands.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/map_client.hpp"
#include "fabmap/word_file.hpp"

namespace fabmap::cli {

namespace {

using Clock = std::chrono::steady_clock;

struct StreamOptions {
  std::string robot, images, words, out, partition = "fabmap";
  std::vector<std::string> extensions;
  std::uint32_t domain = 0;
  double rate = 10.0;
  bool localizeOnly = false;
  std::size_t start = 0;
  std::optional<std::size_t> stop;
  std::uint32_t timeoutMs = 1000, waitMs = 20000;
  int attempts = 30;
};

void stream(const StreamOptions& o) {
  if (o.images.empty() == o.words.empty())
    throw Error("give the sequence as --images DIR or --words FILE");
  if (!(o.rate >= 0.0)) throw Error(fmt::format("--rate must be >= 0 (got {})", o.rate));
  ClientOptions options;
  options.domain = static_cast<dds_domainid_t>(o.domain);
  options.partition = o.partition;
  options.robot = o.robot;
  options.timeout = std::chrono::milliseconds(o.timeoutMs);
  options.attempts = o.attempts;
  options.localizeOnly = o.localizeOnly;
  MapClient client(options);
  client.waitForServer(std::chrono::milliseconds(o.waitMs));
  const auto& vocabulary = client.vocabulary();
  spdlog::info("robot '{}': server found, vocabulary {} (V = {})", o.robot,
               formatModelId(vocabulary.vocabularyId), vocabulary.size);

  std::vector<std::string> names;
  std::vector<Observation> sequence;
  std::vector<std::filesystem::path> files;
  if (!o.words.empty()) {
    WordData data = readWordFile(o.words);
    if (data.vocabularySize != vocabulary.size)
      throw Error(fmt::format("word file '{}' has V = {} words, the server's vocabulary V = {}",
                              o.words, data.vocabularySize, vocabulary.size));
    sequence = std::move(data.observations);
    for (std::size_t k = 0; k < sequence.size(); ++k)
      names.push_back(fmt::format("line {}", k + 2));
  } else {
    files = listImages(o.images, o.extensions);
    for (const auto& f : files) names.push_back(f.filename().string());
  }
  const std::size_t n = names.size();
  const std::size_t stop = std::min(n, o.stop.value_or(n));
  std::optional<fmt::ostream> out;
  if (!o.out.empty()) {
    out.emplace(fmt::output_file(o.out));
    out->print(
        "query,image,status,decision,place,place_creator,best_place,best_posterior,"
        "new_place_probability,repeated,round_trip_ms,server_ms,compute_ms,map_places,features,"
        "verified,inliers,message\n");
  }
  const auto period =
      o.rate > 0 ? std::chrono::duration<double>(1.0 / o.rate) : std::chrono::duration<double>(0);
  auto next = Clock::now();
  std::size_t loops = 0, errors = 0;
  for (std::size_t k = o.start; k < stop; ++k) {
    std::this_thread::sleep_until(next);
    next += std::chrono::duration_cast<Clock::duration>(period);
    const std::uint8_t mode = o.localizeOnly ? wire::kLocalizeOnly : wire::kLocalizeAndAdd;
    Vocabulary::ImageWords image;
    if (files.empty()) {
      image.words = sequence[k];
    } else {
      image = client.wordsOfImage(loadGreyImage(files[k]));
    }
    const auto sent = Clock::now();
    const wire::ReplyMsg r = client.query(k, image, mode);
    const double rtt = std::chrono::duration<double, std::milli>(Clock::now() - sent).count();
    std::uint32_t inliers = 0;  // of the candidate that passed, else the best tried
    for (const auto& v : r.verification)
      if (v.passed || (!r.verified && v.inliers > inliers)) inliers = v.inliers;
    const char* decision = r.decision == wire::kLoopClosure ? "loop-closure"
                           : r.decision == wire::kNewPlace  ? "new-place"
                                                            : "none";
    if (r.status != wire::kOk) {
      ++errors;
      spdlog::warn("{}: {}: {}", names[k], wire::statusName(r.status), r.message);
    } else if (r.decision == wire::kLoopClosure) {
      ++loops;
      spdlog::info("{}: loop closure with place {} (made by '{}'), p = {:.4f}, {}, {:.1f} ms",
                   names[k], r.place, r.placeCreator, r.bestPosterior,
                   r.verified ? fmt::format("verified, {} inliers", inliers) : "unverified", rtt);
    } else if (o.localizeOnly && r.hasBest) {
      spdlog::info("{}: best place {} p = {:.4f}, new place {:.4f}", names[k], r.bestPlace,
                   r.bestPosterior, r.newPlaceProbability);
    }
    if (out) {
      out->print("{},{},{},{},{},{},{},{},{},{},{:.3f},{:.3f},{:.3f},{},{},{},{},\"{}\"\n", k,
                 names[k], wire::statusName(r.status), decision, r.place, r.placeCreator,
                 r.hasBest ? std::to_string(r.bestPlace) : "", r.bestPosterior,
                 r.newPlaceProbability, r.repeated ? 1 : 0, rtt, r.serverMs, r.computeMs,
                 r.mapPlaces, image.features.features.size(), r.verified ? 1 : 0, inliers,
                 r.message);
    }
  }
  spdlog::info("robot '{}': {} observations sent, {} loop closures, {} errors, {} resends", o.robot,
               stop - std::min(o.start, stop), loops, errors, client.resends());
}

}  // namespace

void addStreamCommand(CLI::App& app) {
  auto o = std::make_shared<StreamOptions>();
  auto* c = app.add_subcommand("stream", "stream a robot's sequence to the map server over DDS");
  c->add_option("--robot", o->robot, "robot name (at most 64 bytes)")->required();
  auto* images = c->add_option("--images", o->images, "folder of images, quantized here");
  auto* words = c->add_option("--words", o->words, "word file of the sequence");
  images->excludes(words);
  c->add_option("--ext", o->extensions, "image extensions to read")->delimiter(',');
  c->add_flag("--localize-only", o->localizeOnly,
              "only ask where the robot is, on fabmap_localize: no map change");
  c->add_option("--rate", o->rate, "observations per second (0 = as fast as replies come)")
      ->capture_default_str();
  c->add_option("--domain", o->domain, "DDS domain id")->capture_default_str();
  c->add_option("--partition", o->partition, "DDS partition")->capture_default_str();
  c->add_option("--out", o->out, "CSV of the replies");
  c->add_option("--start", o->start, "first observation to send");
  c->add_option("--stop", o->stop, "send observations before this index only");
  c->add_option("--timeout-ms", o->timeoutMs, "wait this long for a reply before resending")
      ->capture_default_str();
  c->add_option("--attempts", o->attempts, "sends of one observation before giving up")
      ->capture_default_str();
  c->add_option("--wait-ms", o->waitMs, "wait this long for the server at start")
      ->capture_default_str();
  c->callback([o] { stream(*o); });
}

}  // namespace fabmap::cli
