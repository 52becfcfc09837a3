// libFuzzer target: the map server's request handler fed raw serialized samples, as a peer
// on the network could send them. Each input goes through Cyclone's validating decoder (what
// a reader does on receipt) and, when Cyclone accepts it, into MapServer::handle: the real
// server, with a real LMDB database and a real DDS participant on loopback.
//
// Every request must get a reply naming the request's robot and sequence with a known
// status; `internal` (the storage or the engine failed) is a finding, as is any crash or
// sanitizer report. The map is started afresh every kRestartEvery accepted requests so that
// its growth does not slow the run down.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <memory>

#include "fabmap/map_server.hpp"
#include "fabmap/raw_samples.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace fabmap;

constexpr std::uint64_t kRestartEvery = 4000;

struct Harness {
  std::filesystem::path dir;
  ServerConfig config;
  std::unique_ptr<MapServer> server;
  std::unique_ptr<dds::Endpoints> codecEndpoints;
  std::unique_ptr<wire::ObservationCodec> codec;
  std::uint64_t accepted = 0, generation = 0;
  // For the report at exit: inputs, those Cyclone decoded, those answered ok.
  std::uint64_t inputs = 0, decoded = 0, answered = 0;

  void startServer() {
    server.reset();
    config.database = dir / ("map-" + std::to_string(generation++) + ".db");
    std::filesystem::remove_all(dir / ("map-" + std::to_string(generation - 2) + ".db"));
    server = std::make_unique<MapServer>(config);
    accepted = 0;
  }
};

Harness* harness = nullptr;

void cleanUp() {
  if (!harness) return;
  std::fprintf(stderr,
               "fuzz_request: %llu inputs, %llu decoded by Cyclone, %llu answered ok, %llu maps\n",
               static_cast<unsigned long long>(harness->inputs),
               static_cast<unsigned long long>(harness->decoded),
               static_cast<unsigned long long>(harness->answered),
               static_cast<unsigned long long>(harness->generation));
  harness->codec.reset();
  harness->codecEndpoints.reset();
  harness->server.reset();
  std::filesystem::remove_all(harness->dir);
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  fuzz::quietLogs();
  // DDS traffic stays on loopback whatever the environment says.
  ::setenv("CYCLONEDDS_URI", "file://" FABMAP_LOOPBACK_CONFIG, 1);
  harness = new Harness;
  harness->dir = testing::freshFolder("fuzz-request");
  std::filesystem::create_directories(harness->dir);
  const auto& w = fuzz::world();
  saveModel(w.model, harness->dir / "model.fabmap");
  ServerConfig& c = harness->config;
  const char* domain = std::getenv("FABMAP_FUZZ_DOMAIN");
  c.domain = domain ? std::atoi(domain) : 25;
  c.partition = "fabmap-fuzz-" + std::to_string(::getpid());
  c.model = harness->dir / "model.fabmap";
  c.store.durability = Durability::Batched;
  c.maxWords = 64;
  harness->startServer();
  harness->codecEndpoints = std::make_unique<dds::Endpoints>(c.domain, c.partition + "-codec");
  harness->codec = std::make_unique<wire::ObservationCodec>(*harness->codecEndpoints);
  std::atexit(cleanUp);

  const std::uint64_t id = harness->server->map().store().modelId();
  auto seed = [&](const std::string& name, wire::ObservationMsg m) {
    const auto bytes = harness->codec->encode(m);
    fuzz::writeSeed(name, {reinterpret_cast<const char*>(bytes.data()), bytes.size()});
  };
  for (int i = 0; i < 4; ++i) {
    wire::ObservationMsg m;
    m.robot = "robot-" + std::to_string(i % 2);
    m.sequence = static_cast<std::uint64_t>(i);
    m.vocabularyId = id;
    m.mode = i == 3 ? wire::kLocalizeOnly : wire::kLocalizeAndAdd;
    m.words = w.observation(i % 2, static_cast<std::uint64_t>(i));
    seed("observation-" + std::to_string(i), m);
    // The same with features (geometric verification): a word and a position per feature.
    m.sequence += 100;
    m.imageWidth = 640;
    m.imageHeight = 480;
    for (std::size_t k = 0; k < m.words.size(); ++k)
      m.features.push_back({m.words[k], static_cast<float>(k % 640), static_cast<float>(k % 480)});
    seed("observation-features-" + std::to_string(i), m);
  }
  wire::ObservationMsg empty;
  empty.robot = "r";
  empty.vocabularyId = id;
  seed("empty", empty);
  wire::ObservationMsg bad = empty;
  bad.words = {5, 3, 3, 900000};
  seed("bad-words", bad);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  Harness& h = *harness;
  ++h.inputs;
  const auto request = h.codec->decode({reinterpret_cast<const std::byte*>(data), size});
  if (!request) return 0;  // Cyclone refuses it: it never reaches the server
  ++h.decoded;
  // The last byte's low bit picks the topic the request came on (fabmap_localize refuses
  // map-changing requests).
  const auto topic =
      size > 0 && (data[size - 1] & 1) ? dds::TopicKind::Localize : dds::TopicKind::Observation;
  const wire::ReplyMsg reply = h.server->handle(*request, topic);
  h.answered += reply.status == wire::kOk;
  if (reply.robot != request->robot.substr(0, wire::kMaxName) ||
      reply.sequence != request->sequence || reply.status < wire::kOk ||
      reply.status == wire::kInternal || reply.status > wire::kBadFeatures ||
      reply.message.size() > wire::kMaxMessage)
    __builtin_trap();
  if (reply.status == wire::kOk && !reply.repeated && request->mode == wire::kLocalizeAndAdd &&
      ++h.accepted >= kRestartEvery)
    h.startServer();
  return 0;
}
