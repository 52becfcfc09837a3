// The real `fabmap serve` process over Cyclone DDS on loopback (CYCLONEDDS_URI is set by
// CTest to deploy/cyclonedds-loopback.xml), driven by MapClient: malformed requests get an
// error reply naming the problem, change nothing, and the server goes on serving.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <numeric>
#include <thread>

#include "fabmap/map_client.hpp"
#include "fabmap/place_store.hpp"
#include "server_process.hpp"
#include "store_support.hpp"

namespace fabmap {
namespace {

constexpr dds_domainid_t kDomain = 21;

class ServiceTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = new testing::StoreWorld(testing::storeWorld());
    dir_ = testing::freshFolder("service");
    std::filesystem::create_directories(dir_);
    saveModel(world_->model, dir_ / "model.fabmap");
    std::ofstream(dir_ / "server.yaml") << "domain: " << kDomain << "\n"
                                        << "model: model.fabmap\n"
                                        << "database: map.db\n"
                                        << "limits: {max_words: 50, max_features: 40, "
                                           "queue_per_robot: 8}\n"
                                        << "status_period_ms: 100\n"
                                        << "threads: 2\n";  // the threaded pass too
    server_ = new testing::ServerProcess(dir_ / "server.yaml");
    server_->start();
  }
  static void TearDownTestSuite() {
    const int status = server_->stop(SIGTERM);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
        << "the server did not stop cleanly on SIGTERM (status " << status << ")";
    delete server_;
    delete world_;
  }

  static MapClient& client() {
    static MapClient* c = [] {
      ClientOptions o;
      o.domain = kDomain;
      o.robot = "probe";
      o.timeout = std::chrono::milliseconds(2000);
      o.attempts = 5;
      auto* made = new MapClient(o);
      made->waitForServer(std::chrono::seconds(30));
      return made;
    }();
    return *c;
  }

  wire::ObservationMsg request(std::string robot, std::uint64_t sequence,
                               std::vector<std::uint32_t> words) {
    wire::ObservationMsg m;
    m.robot = std::move(robot);
    m.sequence = sequence;
    m.vocabularyId = client().vocabularyId();
    m.words = std::move(words);
    return m;
  }

  void expectRefused(const wire::ObservationMsg& m, std::int32_t status, const std::string& text) {
    const wire::ReplyMsg r = client().send(m);
    EXPECT_EQ(r.status, status) << wire::statusName(r.status) << ": " << r.message;
    EXPECT_NE(r.message.find(text), std::string::npos) << r.message;
    EXPECT_EQ(r.decision, wire::kNone);
  }

  static testing::StoreWorld* world_;
  static std::filesystem::path dir_;
  static testing::ServerProcess* server_;
};

testing::StoreWorld* ServiceTest::world_ = nullptr;
std::filesystem::path ServiceTest::dir_;
testing::ServerProcess* ServiceTest::server_ = nullptr;

TEST_F(ServiceTest, PublishesItsVocabularyAndStatus) {
  EXPECT_EQ(client().vocabularyId(), modelId(world_->model));
  EXPECT_EQ(client().vocabulary().size, 400u);
  EXPECT_EQ(client().vocabulary().dimension, 0u);  // trained from words: no visual vocabulary
  std::optional<wire::StatusMsg> status;
  for (int i = 0; i < 100 && !status; ++i) {
    status = client().status();
    if (!status) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(status.has_value());
  EXPECT_EQ(status->vocabularyId, modelId(world_->model));
  EXPECT_EQ(status->server, "fabmap-server");
}

TEST_F(ServiceTest, MalformedRequestsGetAnErrorReplyAndChangeNothing) {
  auto z = world_->observation(0, 0);
  ASSERT_GE(z.size(), 2u);
  ASSERT_EQ(client().send(request("alpha", 0, z)).status, wire::kOk);

  auto wrongVocabulary = request("alpha", 1, z);
  wrongVocabulary.vocabularyId ^= 1;
  expectRefused(wrongVocabulary, wire::kWrongVocabulary, "is not the server's");
  expectRefused(request("alpha", 1, {3, 400}), wire::kBadWords, "word id 400");
  expectRefused(request("alpha", 1, {3, 3, 7}), wire::kBadWords, "appears twice");
  expectRefused(request("alpha", 1, {7, 3}), wire::kBadWords, "not ascending");
  std::vector<std::uint32_t> many(60);
  std::iota(many.begin(), many.end(), 0);
  expectRefused(request("alpha", 1, many), wire::kBadWords, "more than the server's limit of 50");
  auto badMode = request("alpha", 1, z);
  badMode.mode = 7;
  expectRefused(badMode, wire::kBadMode, "unknown mode 7");
  expectRefused(request("", 1, z), wire::kBadRobot, "empty");
  expectRefused(request("bad\x01name", 1, z), wire::kBadRobot, "control character");
  expectRefused(request("\xff\xfe", 1, z), wire::kBadRobot, "not valid UTF-8");

  // Malformed features for geometric verification.
  auto withFeatures = [&](std::uint64_t sequence, std::vector<wire::FeatureMsg> features,
                          std::uint32_t width = 100, std::uint32_t height = 80) {
    auto m = request("alpha", sequence, z);
    m.imageWidth = width;
    m.imageHeight = height;
    m.features = std::move(features);
    return m;
  };
  WordId absent = 0;
  while (std::binary_search(z.begin(), z.end(), absent)) ++absent;
  expectRefused(withFeatures(1, {{z[0], 100.0f, 10.0f}}), wire::kBadFeatures,
                "outside the 100 x 80 image");
  expectRefused(withFeatures(1, {{z[0], 5.0f, -0.5f}}), wire::kBadFeatures, "outside");
  expectRefused(withFeatures(1, {{400, 5.0f, 5.0f}}), wire::kBadFeatures,
                "word id 400, out of range");
  {
    // A feature whose word the observation does not hold is one for the check alone
    // (FeatureOptions::verificationContrast): answered. Localize-only, so the map is unchanged.
    auto checkOnly = withFeatures(0, {{absent, 5.0f, 5.0f}, {z[0], 6.0f, 6.0f}});
    checkOnly.robot = "check-only";
    checkOnly.mode = wire::kLocalizeOnly;
    const wire::ReplyMsg r = client().send(checkOnly);
    EXPECT_EQ(r.status, wire::kOk) << r.message;
    EXPECT_TRUE(r.verifiable);
  }
  expectRefused(withFeatures(1, {{z[0], 5.0f, 5.0f}}, 0, 0), wire::kBadFeatures, "0 x 0");
  expectRefused(withFeatures(1, std::vector<wire::FeatureMsg>(41, {z[0], 5.0f, 5.0f})),
                wire::kBadFeatures, "41 features, more than the server's limit of 40");

  // Sequence numbers: a repeat gets the stored reply, going back is refused.
  ASSERT_EQ(client().send(request("alpha", 10, world_->observation(0, 1))).status, wire::kOk);
  const wire::ReplyMsg repeat = client().send(request("alpha", 10, world_->observation(0, 1)));
  EXPECT_EQ(repeat.status, wire::kOk);
  EXPECT_TRUE(repeat.repeated);
  expectRefused(request("alpha", 5, world_->observation(0, 2)), wire::kBadSequence,
                "is not after its last (10)");

  // Localize-only from a robot the map has never seen: an answer, no change.
  auto localize = request("visitor", 0, world_->observation(0, 1));
  localize.mode = wire::kLocalizeOnly;
  const wire::ReplyMsg l = client().send(localize);
  EXPECT_EQ(l.status, wire::kOk);
  EXPECT_EQ(l.decision, wire::kNone);
  EXPECT_TRUE(l.hasBest);
  EXPECT_EQ(l.mapPlaces, 2u);  // alpha's two observations, each a new place (recent excluded)

  // An observation without words is an observation: answered.
  const wire::ReplyMsg empty = client().send(request("empty-robot", 0, {}));
  EXPECT_EQ(empty.status, wire::kOk) << empty.message;

  // Over the wire bound: the sender's DDS refuses to serialize it; nothing is sent.
  {
    dds::Endpoints endpoints(kDomain, "fabmap");
    dds::Entity writer = endpoints.makeWriter(dds::TopicKind::Observation);
    std::vector<std::uint32_t> tooMany(wire::kMaxWords + 1);
    std::iota(tooMany.begin(), tooMany.end(), 0);
    EXPECT_THROW(wire::write(writer.get(), request("alpha", 20, tooMany)), dds::DdsError);
  }

  // Well-formed features are taken, stored and said to be verifiable.
  std::vector<wire::FeatureMsg> features;
  for (WordId q : z) features.push_back({q, 10.0f + static_cast<float>(q % 50), 20.0f});
  const wire::ReplyMsg verifiable = client().send(withFeatures(30, features));
  EXPECT_EQ(verifiable.status, wire::kOk) << verifiable.message;
  EXPECT_TRUE(verifiable.verifiable);

  // After all of that the server serves others as before.
  const wire::ReplyMsg other = client().query(0, world_->observation(1, 0));
  EXPECT_EQ(other.status, wire::kOk);
  EXPECT_NE(other.decision, wire::kNone);
}

TEST_F(ServiceTest, ALocalizingRobotIsTrackedAndAResendGetsTheSameAnswer) {
  auto ask = [&](const std::string& robot, std::uint64_t sequence, std::size_t k) {
    auto m = request(robot, sequence, world_->observation(1, k));
    m.mode = wire::kLocalizeOnly;
    const wire::ReplyMsg r = client().send(m);
    EXPECT_EQ(r.status, wire::kOk) << r.message;
    EXPECT_EQ(r.decision, wire::kNone);
    return r;
  };
  auto same = [](const wire::ReplyMsg& a, const wire::ReplyMsg& b) {
    if (a.top.size() != b.top.size() || a.newPlaceProbability != b.newPlaceProbability)
      return false;
    for (std::size_t i = 0; i < a.top.size(); ++i)
      if (a.top[i].place != b.top[i].place || a.top[i].posterior != b.top[i].posterior)
        return false;
    return true;
  };
  for (std::uint64_t k = 0; k < 6; ++k)
    ASSERT_EQ(client().send(request("mapper", k, world_->observation(1, k))).status, wire::kOk);
  const wire::ReplyMsg first = ask("walker", 0, 0);
  const wire::ReplyMsg second = ask("walker", 1, 1);
  ASSERT_FALSE(second.top.empty());
  // Its belief after the first query is the prior of the second: not what a stranger gets.
  EXPECT_FALSE(same(second, ask("stranger", 0, 1)));
  // A resend of the last query: answered from the state it first had, not twice filtered.
  EXPECT_TRUE(same(ask("walker", 1, 1), second));
  EXPECT_TRUE(same(ask("walker", 1, 1), second));
  // An older sequence number: answered on its own (as a robot never seen before would be).
  EXPECT_TRUE(same(ask("walker", 0, 0), ask("newcomer", 0, 0)));
  EXPECT_TRUE(same(first, ask("another", 0, 0)));
  // The track goes on from the last query as if the resends had not happened.
  const wire::ReplyMsg third = ask("walker", 2, 2);
  EXPECT_EQ(third.status, wire::kOk);
}

TEST_F(ServiceTest, TheLocalizeTopicTakesNoMapChanges) {
  // A localize-only client writes on fabmap_localize only (what a viewer's DDS Security
  // permissions grant): it gets answers, and a map-changing request there is refused.
  ClientOptions o;
  o.domain = kDomain;
  o.robot = "viewer";
  o.timeout = std::chrono::milliseconds(2000);
  o.attempts = 5;
  o.localizeOnly = true;
  MapClient viewer(o);
  viewer.waitForServer(std::chrono::seconds(30));
  const wire::ReplyMsg before = viewer.query(0, world_->observation(0, 3), wire::kLocalizeOnly);
  ASSERT_EQ(before.status, wire::kOk) << before.message;
  EXPECT_EQ(before.decision, wire::kNone);
  EXPECT_THROW(viewer.query(1, world_->observation(0, 4)), Error);
  auto change = request("viewer", 1, world_->observation(0, 4));
  change.mode = wire::kLocalizeAndAdd;
  const wire::ReplyMsg refused = viewer.send(change);
  EXPECT_EQ(refused.status, wire::kBadMode);
  EXPECT_NE(refused.message.find("fabmap_localize carries localize-only requests"),
            std::string::npos)
      << refused.message;
  const wire::ReplyMsg after = viewer.query(2, world_->observation(0, 3), wire::kLocalizeOnly);
  EXPECT_EQ(after.status, wire::kOk);
  EXPECT_EQ(after.mapPlaces, before.mapPlaces);
}

TEST_F(ServiceTest, AFloodingRobotGetsBusyRepliesAndOthersAreStillServed) {
  // A raw writer bursts 200 requests of one robot without waiting; its queue holds 8.
  dds::Endpoints endpoints(kDomain, "fabmap");
  dds::Entity writer = endpoints.makeWriter(dds::TopicKind::Observation);
  dds::Entity reader = endpoints.makeReader(dds::TopicKind::Reply);
  ASSERT_TRUE(dds::waitForPublicationMatch(writer.get(), 1, std::chrono::seconds(20)));
  ASSERT_TRUE(dds::waitForSubscriptionMatch(reader.get(), 1, std::chrono::seconds(20)));
  for (std::uint64_t k = 0; k < 200; ++k)
    wire::write(writer.get(), request("flood", k, world_->observation(0, k)));
  const wire::ReplyMsg calm = client().query(1, world_->observation(1, 7));
  EXPECT_EQ(calm.status, wire::kOk) << calm.message;
  std::size_t ok = 0, busy = 0;
  const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (std::chrono::steady_clock::now() < until && ok + busy < 200) {
    for (const auto& r : wire::takeReplies(reader.get())) {
      if (r.robot != "flood") continue;
      ok += r.status == wire::kOk;
      busy += r.status == wire::kBusy;
      if (r.status == wire::kBusy) {
        EXPECT_NE(r.message.find("retry later"), std::string::npos);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  // Replies of requests DDS's keep-last history overwrote before the server took them never
  // come: a flooding robot loses its own requests, nobody else's.
  std::printf("flood of 200: %zu answered, %zu busy, %zu not taken\n", ok, busy, 200 - ok - busy);
  EXPECT_GT(busy, 0u) << ok << " ok";
  EXPECT_GT(ok, 0u);
}

TEST_F(ServiceTest, RobotsShareOneMap) {
  // Two robots walking the same world: the second closes loops on the first one's places,
  // and each reply names the robot whose place it is.
  ClientOptions o;
  o.domain = kDomain;
  o.robot = "walker-a";
  MapClient a(o);
  o.robot = "walker-b";
  MapClient b(o);
  a.waitForServer(std::chrono::seconds(30));
  b.waitForServer(std::chrono::seconds(30));
  for (std::uint64_t s = 0; s < 150; ++s)
    ASSERT_EQ(a.query(s, world_->stream[s]).status, wire::kOk);
  std::size_t onA = 0;
  for (std::uint64_t s = 0; s < 150; ++s) {
    const wire::ReplyMsg r = b.query(s, world_->stream[s]);
    ASSERT_EQ(r.status, wire::kOk) << r.message;
    onA += r.decision == wire::kLoopClosure && r.placeCreator == "walker-a";
  }
  EXPECT_GT(onA, 50u) << "walker-b should recognise most of walker-a's places";
}

}  // namespace
}  // namespace fabmap
