// PlaceStore and PersistentMap on a real LMDB database in a temporary folder.

#include <gtest/gtest.h>

#include <fstream>

#include "fabmap/lmdb.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/store_diff.hpp"
#include "model.pb.h"
#include "store.pb.h"
#include "store_support.hpp"

namespace fabmap {
namespace {

using testing::freshFolder;
using testing::StoreWorld;
using testing::storeWorld;

const char* kRobots[] = {"alpha", "beta"};

// Feeds `count` observations per robot, alternating robots, from sequence `first`.
template <typename Process>
void feed(const StoreWorld& world, std::uint64_t first, std::uint64_t count, Process&& process) {
  for (std::uint64_t s = first; s < first + count; ++s)
    for (int robot = 0; robot < 2; ++robot) process(robot, s, world.observation(robot, s));
}

std::unique_ptr<PersistentMap> openMap(const std::filesystem::path& db, const Model& model) {
  return std::make_unique<PersistentMap>(openOrCreateStore(db, model), model.parameters);
}

// Writes a value as PlaceStore would (record bytes + FNV-1a 64), or raw bytes when !sealed.
void writeRaw(const std::filesystem::path& db, const char* table, const std::string& key,
              const std::string& bytes, bool sealed) {
  lmdb::EnvOptions options;
  lmdb::Env env(db, options);
  lmdb::Txn txn(env, false);
  const MDB_dbi dbi = txn.open(table, false);
  std::string value = bytes;
  if (sealed) {
    const std::uint64_t sum = fnv1a64(bytes.data(), bytes.size());
    for (int i = 0; i < 8; ++i) value.push_back(static_cast<char>((sum >> (8 * i)) & 0xff));
  }
  txn.put(dbi, key, value);
  txn.commit();
}

std::string placeKey(std::uint32_t id) {
  return {static_cast<char>(id >> 24), static_cast<char>(id >> 16), static_cast<char>(id >> 8),
          static_cast<char>(id)};
}

class StoreTest : public ::testing::TestWithParam<LikelihoodMethod> {};

// The requirement behind the whole design: a map closed and reopened answers the next
// queries bit for bit like the map that never closed, loop closures and both robots included.
TEST_P(StoreTest, ReopenedMapAnswersLikeTheMapThatNeverClosed) {
  const StoreWorld world = storeWorld(7, GetParam());
  const auto db = freshFolder("reopen");
  const ObservationModel model(world.model.tree, world.model.parameters.detector,
                               world.model.parameters.placePrior);
  LocationFilter never(model, world.model.samplingSet, world.model.parameters.filter);
  std::size_t loops = 0, crossRobot = 0;
  {
    auto map = openMap(db, world.model);
    feed(world, 0, 120, [&](int robot, std::uint64_t s, const Observation& z) {
      const MapAnswer a = map->process(kRobots[robot], s, z, Association::LoopClosure);
      const FilterResult r = never.process(kRobots[robot], z, Association::LoopClosure);
      ASSERT_EQ(a.result->posterior, r.posterior);
      loops += r.decision == Decision::LoopClosure;
      crossRobot += r.decision == Decision::LoopClosure &&
                    a.observation.result.placeCreator != kRobots[robot];
    });
  }
  EXPECT_GT(loops, 10u);
  EXPECT_GT(crossRobot, 0u) << "the world should make robots close loops on each other's places";
  auto reopened = openMap(db, world.model);
  ASSERT_EQ(reopened->filter().places().size(), never.places().size());
  for (PlaceId i = 0; i < never.places().size(); ++i)
    ASSERT_EQ(reopened->filter().places().place(i), never.places().place(i));
  for (const char* robot : kRobots) EXPECT_EQ(reopened->filter().robot(robot), never.robot(robot));
  feed(world, 120, 60, [&](int robot, std::uint64_t s, const Observation& z) {
    const MapAnswer a = reopened->process(kRobots[robot], s, z, Association::LoopClosure);
    const FilterResult r = never.process(kRobots[robot], z, Association::LoopClosure);
    ASSERT_EQ(a.result->posterior, r.posterior) << "robot " << robot << " sequence " << s;
    ASSERT_EQ(a.result->newPlacePosterior, r.newPlacePosterior);
    ASSERT_EQ(a.result->decision, r.decision);
  });
  EXPECT_TRUE(reopened->store().check().ok());
}

INSTANTIATE_TEST_SUITE_P(Methods, StoreTest,
                         ::testing::Values(LikelihoodMethod::Full, LikelihoodMethod::Bailout),
                         [](const auto& info) { return toString(info.param); });

TEST(Store, TheReplicationLogSurvivesAReopenAndTwoReplicasCompareEqual) {
  // Two maps fed the same observations in the same order hold the same log (digest by
  // digest), before and after a reopen, and diffStores finds them equal; one more
  // observation in one of them is a difference it names, and the digests part there.
  const StoreWorld world = storeWorld(7);
  const auto dbA = freshFolder("log-a"), dbB = freshFolder("log-b");
  std::vector<std::uint64_t> digests;
  {
    auto a = openMap(dbA, world.model);
    auto b = openMap(dbB, world.model);
    feed(world, 0, 30, [&](int robot, std::uint64_t s, const Observation& z) {
      a->process(kRobots[robot], s, z, Association::LoopClosure);
      b->process(kRobots[robot], s, z, Association::LoopClosure);
      ASSERT_EQ(a->lastDigest(), b->lastDigest());
      digests.push_back(a->lastDigest());
    });
    EXPECT_EQ(a->logSize(), 60u);
    const StoredObservation e = a->logEntry(17);
    EXPECT_EQ(e.index, 17u);
    EXPECT_EQ(chainDigest(a->logDigest(16), entryHash(e)), a->logDigest(17));
  }
  {
    auto a = openMap(dbA, world.model);
    ASSERT_EQ(a->logSize(), digests.size());
    for (std::size_t i = 0; i < digests.size(); ++i) ASSERT_EQ(a->logDigest(i), digests[i]) << i;
    const StoreDiff same = diffStores(a->store(), *PlaceStore::open(dbB));
    EXPECT_TRUE(same.equal()) << (same.differences.empty() ? "" : same.differences.front());
    EXPECT_EQ(same.a.observations, 60u);
    a->process("gamma", 0, world.observation(0, 3), Association::LoopClosure);
    EXPECT_NE(a->lastDigest(), digests.back());
    const StoreDiff differ = diffStores(a->store(), *PlaceStore::open(dbB));
    EXPECT_FALSE(differ.equal());
    bool named = false;
    for (const auto& d : differ.differences)
      named |=
          d.find("observation (robot 'gamma', sequence 0): only in the first") != std::string::npos;
    EXPECT_TRUE(named);
  }
  std::filesystem::remove_all(dbA);
  std::filesystem::remove_all(dbB);
}

TEST(Store, TheTermIsKeptAndNeverGoesBack) {
  const StoreWorld world = storeWorld(7);
  const auto db = freshFolder("term");
  {
    auto store = PlaceStore::create(db, world.model);
    EXPECT_EQ(store->term(), 0u);
    store->setTerm(3);
    store->setTerm(3);
    EXPECT_THROW(store->setTerm(2), StoreError);
  }
  auto store = PlaceStore::open(db);
  EXPECT_EQ(store->term(), 3u);
  EXPECT_EQ(store->stats().term, 3u);
  EXPECT_TRUE(store->check().ok());
  std::filesystem::remove_all(db);
}

TEST(Store, RepeatedSequenceReturnsTheStoredAnswerAndChangesNothing) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("repeat");
  auto map = openMap(db, world.model);
  feed(world, 0, 30, [&](int robot, std::uint64_t s, const Observation& z) {
    map->process(kRobots[robot], s, z, Association::LoopClosure);
  });
  const auto before = map->store().stats();
  const auto snapshot = map->filter().robot("alpha");
  const MapAnswer again =
      map->process("alpha", 12, world.observation(0, 12), Association::LoopClosure);
  EXPECT_TRUE(again.repeated);
  EXPECT_FALSE(again.result.has_value());
  EXPECT_EQ(again.observation, *map->store().findObservation("alpha", 12));
  EXPECT_EQ(map->store().stats().transactionId, before.transactionId);
  EXPECT_EQ(map->filter().robot("alpha"), snapshot);
  // A sequence number below the last that was never stored is refused.
  map->process("gamma", 10, world.observation(0, 1), Association::LoopClosure);
  EXPECT_THROW(map->process("gamma", 5, world.observation(0, 2), Association::LoopClosure), Error);
}

TEST(Store, LocalizeOnlyNeverChangesTheMapOrTheDatabase) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("localize");
  auto map = openMap(db, world.model);
  feed(world, 0, 20, [&](int robot, std::uint64_t s, const Observation& z) {
    map->process(kRobots[robot], s, z, Association::LoopClosure);
  });
  const auto before = map->store().stats();
  const std::size_t places = map->filter().places().size();
  const MapAnswer a =
      map->process("visitor", 0, world.observation(0, 5), Association::LocalizeOnly);
  ASSERT_TRUE(a.result.has_value());
  EXPECT_TRUE(a.result->hasBest);
  EXPECT_EQ(map->filter().places().size(), places);
  EXPECT_EQ(map->store().stats().transactionId, before.transactionId);
  EXPECT_FALSE(map->filter().robot("visitor").has_value());
}

TEST(Store, BadObservationsAreRefusedBeforeAnythingChanges) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("bad-input");
  auto map = openMap(db, world.model);
  map->process("alpha", 0, world.observation(0, 0), Association::LoopClosure);
  const auto tx = map->store().stats().transactionId;
  EXPECT_THROW(map->process("alpha", 1, {3, 400}, Association::LoopClosure), Error);  // id >= V
  EXPECT_THROW(map->process("alpha", 1, {5, 3}, Association::LoopClosure), Error);    // unsorted
  EXPECT_THROW(map->process("", 1, {3}, Association::LoopClosure), Error);
  EXPECT_THROW(map->process(std::string("a\0b", 3), 1, {3}, Association::LoopClosure), Error);
  EXPECT_THROW(map->process("\xff\xfe", 1, {3}, Association::LoopClosure), Error);  // not UTF-8
  EXPECT_THROW(map->process("\xc0\x80", 1, {3}, Association::LoopClosure), Error);  // overlong
  EXPECT_THROW(map->process(std::string(65, 'r'), 1, {3}, Association::LoopClosure), Error);
  map->process(
      "r\xc3\xb6"
      "bot",
      1, {3}, Association::LoopClosure);                  // UTF-8 is fine
  EXPECT_EQ(map->store().stats().transactionId, tx + 1);  // only the good one
  EXPECT_EQ(map->filter().places().size(), 2u);
}

TEST(Store, AFailedCommitLeavesMemoryEqualToTheDatabase) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("full");
  StoreOptions tiny;
  tiny.mapSize = 256 * 1024;  // fills up after a few hundred observations
  PersistentMap map(openOrCreateStore(db, world.model, tiny), world.model.parameters);
  bool failed = false;
  std::uint64_t s = 0;
  for (; s < 5000 && !failed; ++s) {
    try {
      map.process("alpha", s, world.observation(0, s), Association::LoopClosure);
    } catch (const Error& e) {
      failed = true;
      EXPECT_NE(std::string(e.what()).find("MDB_MAP_FULL"), std::string::npos) << e.what();
    }
  }
  ASSERT_TRUE(failed) << "the database never filled up";
  // What the map holds is what the database holds: the failed observation is in neither.
  EXPECT_EQ(map.filter().places().size(), map.store().stats().places);
  EXPECT_EQ(map.lastSequence("alpha"), s - 2);
  EXPECT_FALSE(map.store().findObservation("alpha", s - 1).has_value());
  EXPECT_TRUE(map.store().check().ok());
}

TEST(Store, ReopensWithASmallerExcludeRecent) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("exclude");
  {
    feed(world, 0, 20,
         [map = openMap(db, world.model)](int robot, std::uint64_t s, const Observation& z) {
           map->process(kRobots[robot], s, z, Association::LoopClosure);
         });
  }
  ModelParameters p = world.model.parameters;
  p.filter.excludeRecent = 3;
  PersistentMap map(openOrCreateStore(db, world.model), p);
  EXPECT_EQ(map.filter().robot("alpha")->recent.size(), 3u);
}

TEST(Store, RefusesAnotherModelANewerSchemaAndMissingDatabases) {
  const StoreWorld world = storeWorld(7);
  const StoreWorld other = storeWorld(8);
  const auto db = freshFolder("refuse");
  { openMap(db, world.model); }
  try {
    PlaceStore::open(db, {}, modelId(other.model));
    FAIL() << "opened with another model";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("was built with model"), std::string::npos) << e.what();
  }
  EXPECT_THROW(PlaceStore::create(db, world.model), StoreError);  // already there
  EXPECT_THROW(PlaceStore::open(freshFolder("missing")), StoreError);

  proto::StoreInfo info;
  info.set_schema_version(kStoreSchemaVersion + 1);
  info.set_model_id(modelId(world.model));
  writeRaw(db, "meta", "info", info.SerializeAsString(), true);
  try {
    PlaceStore::open(db);
    FAIL() << "opened a newer schema";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("newer than this build"), std::string::npos) << e.what();
  }
}

TEST(Store, AVersionOneDatabaseIsRefusedUntilUpgradedAndKeepsEveryRecord) {
  // A version-1 database: its model's vocabulary does not record the feature count.
  StoreWorld world = storeWorld(9);
  cv::Mat centers(static_cast<int>(world.model.vocabularySize()), 128, CV_32F);
  cv::randu(centers, 0.0f, 1.0f);
  world.model.vocabulary.emplace(FeatureOptions{}, centers, Quantizer::Exact);
  const auto db = freshFolder("version1");
  std::vector<StoredObservation> before;
  {
    auto map = openMap(db, world.model);
    feed(world, 0, 12, [&](int robot, std::uint64_t s, const Observation& z) {
      map->process(kRobots[robot], s, z, Association::LoopClosure);
    });
    map->store().forEachObservation([&](const StoredObservation& o) { before.push_back(o); });
  }
  proto::Model old;
  ASSERT_TRUE(old.ParseFromString(serializeModel(world.model)));
  old.mutable_vocabulary()->clear_max_features();
  const std::string payload = old.SerializeAsString();
  proto::StoreInfo info;
  info.set_schema_version(1);
  info.set_model_id(fnv1a64(payload.data(), payload.size()));
  writeRaw(db, "meta", "model", payload, false);
  writeRaw(db, "meta", "info", info.SerializeAsString(), true);

  try {
    PlaceStore::open(db);
    FAIL() << "opened a version-1 database";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("fabmap db upgrade"), std::string::npos) << e.what();
  }
  const std::string done = PlaceStore::upgrade(db);
  EXPECT_NE(done.find("schema 1 -> 2"), std::string::npos) << done;
  EXPECT_NE(done.find("1500 features"), std::string::npos) << done;
  EXPECT_NE(PlaceStore::upgrade(db).find("already has schema version 2"), std::string::npos);

  auto store = PlaceStore::open(db);
  EXPECT_EQ(store->stats().schemaVersion, kStoreSchemaVersion);
  ASSERT_TRUE(store->model().vocabulary.has_value());
  EXPECT_EQ(store->model().vocabulary->features().maxFeatures, 1500);
  EXPECT_TRUE(store->check().ok());
  std::vector<StoredObservation> after;
  store->forEachObservation([&](const StoredObservation& o) { after.push_back(o); });
  EXPECT_EQ(after, before);  // every observation as it was, none with features

  // It serves on: the old places have no features and cannot be verified, so a query with
  // features that FAB-MAP matches to one of them makes a new place instead.
  ModelParameters p = store->model().parameters;
  PersistentMap map(std::move(store), p);
  const std::size_t places = map.filter().places().size();
  ObservationFeatures features{100, 100, {}};
  const Observation z = world.observation(0, 3);
  for (WordId q : z) features.features.push_back({q, 50.0f, 50.0f});
  const MapAnswer a = map.process("gamma", 0, z, Association::LoopClosure, features);
  EXPECT_TRUE(a.observation.result.verifiable);
  EXPECT_FALSE(a.observation.result.verified);
  EXPECT_EQ(a.observation.result.decision, Decision::NewPlace);
  EXPECT_EQ(map.filter().places().size(), places + 1);
}

TEST(Store, DamagedRecordIsReportedWithItsKey) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("damaged");
  {
    auto map = openMap(db, world.model);
    feed(world, 0, 10, [&](int robot, std::uint64_t s, const Observation& z) {
      map->process(kRobots[robot], s, z, Association::LoopClosure);
    });
  }
  writeRaw(db, "places", placeKey(3), "not a place record at all", false);
  try {
    openMap(db, world.model);
    FAIL() << "loaded a damaged place";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("place 3"), std::string::npos) << e.what();
  }
  const CheckReport report = PlaceStore::open(db)->check();
  ASSERT_FALSE(report.ok());
  EXPECT_NE(report.problems.front().find("place 3"), std::string::npos);
}

TEST(Store, CheckFindsAPlaceThatDisagreesWithItsObservations) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("inconsistent");
  {
    auto map = openMap(db, world.model);
    feed(world, 0, 10, [&](int robot, std::uint64_t s, const Observation& z) {
      map->process(kRobots[robot], s, z, Association::LoopClosure);
    });
    EXPECT_TRUE(map->store().check().ok());
  }
  proto::PlaceRecord place;
  place.set_id(2);
  place.set_creator("alpha");
  place.set_observations(1);
  place.add_words(1);
  place.add_counts(1);
  writeRaw(db, "places", placeKey(2), place.SerializeAsString(), true);
  const CheckReport report = PlaceStore::open(db)->check();
  ASSERT_FALSE(report.ok());
  EXPECT_NE(report.problems.front().find("place 2"), std::string::npos) << report.problems.front();
}

TEST(Store, ExportImportAndBackupKeepEveryRecord) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("export");
  auto map = openMap(db, world.model);
  feed(world, 0, 40, [&](int robot, std::uint64_t s, const Observation& z) {
    map->process(kRobots[robot], s, z, Association::LoopClosure);
  });
  const auto file = freshFolder("export-file");
  const RecordCounts n = exportStore(map->store(), file, ExportFormat::Binary);
  EXPECT_EQ(n.observations, 80u);
  const auto imported = freshFolder("imported");
  importStore(file, imported);
  const auto backup = freshFolder("backup");
  map->store().backup(backup);
  for (const auto& copy : {imported, backup}) {
    auto other = PlaceStore::open(copy, {}, map->store().modelId());
    std::vector<StoredPlace> a, b;
    map->store().forEachPlace([&](const StoredPlace& p) { a.push_back(p); });
    other->forEachPlace([&](const StoredPlace& p) { b.push_back(p); });
    EXPECT_EQ(a, b);
    std::vector<StoredObservation> c, d;
    map->store().forEachObservation([&](const StoredObservation& o) { c.push_back(o); });
    other->forEachObservation([&](const StoredObservation& o) { d.push_back(o); });
    EXPECT_EQ(c, d);
    EXPECT_EQ(other->findRobot("beta"), map->store().findRobot("beta"));
    EXPECT_TRUE(other->check().ok());
  }
  // A cut export is refused, and leaves no database behind.
  std::filesystem::resize_file(file, std::filesystem::file_size(file) - 30);
  const auto cut = freshFolder("cut");
  EXPECT_THROW(importStore(file, cut), Error);
  EXPECT_FALSE(PlaceStore::exists(cut));
}

TEST(Store, BatchedCommitsSurviveReopening) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("batched");
  StoreOptions options;
  options.durability = Durability::Batched;
  options.batchInterval = std::chrono::milliseconds(20);
  {
    PersistentMap map(openOrCreateStore(db, world.model, options), world.model.parameters);
    feed(world, 0, 25, [&](int robot, std::uint64_t s, const Observation& z) {
      map.process(kRobots[robot], s, z, Association::LoopClosure);
    });
  }
  auto reopened = openMap(db, world.model);
  EXPECT_EQ(reopened->store().stats().observations, 50u);
  EXPECT_TRUE(reopened->store().check().ok());
}

// A decision's checks come back from the database as they were made: passed, inliers, the
// chance bar and the ln NFA included (what a repeated request is answered with, and eval ranks
// by).
TEST(Store, VerificationChecksRoundTripWithTheirChanceBar) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("checks");
  MapChange c;
  c.observation.robot = c.place.creator = c.robot.name = "alpha";
  c.observation.words = world.observation(0, 0);
  c.observation.result.decision = Decision::NewPlace;
  c.observation.result.placeCreator = "alpha";
  c.observation.result.verifiable = true;
  c.observation.result.verification = {{3, 0.75, 26, false, {120, 24, false, 26, 26, 1.25}},
                                       {5, 0.2, 20, true, {40, 18, true, 16, 20, -15.5, 1.25}}};
  c.place.model = placeFromObservation(c.observation.words);
  c.robot.observations = 1;
  c.robot.state.hasCreated = true;
  {
    auto store = PlaceStore::create(db, world.model);
    store->commit(c);
  }
  const auto store = PlaceStore::open(db);
  const auto back = store->findObservation("alpha", 0);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->result.verification, c.observation.result.verification);
  EXPECT_TRUE(back->result.verification[1].check.passed);
  EXPECT_EQ(back->result.verification[0].check.chanceInliers, 26u);
  EXPECT_EQ(back->result.verification[1].check.needed, 20u);
  EXPECT_TRUE(back->result.verification[1].consistent);
  EXPECT_EQ(back->result.verification[1].check.logFalseAlarms, -15.5);
  // A pass by a tight fit: fewer inliers than needed, within 1.25 px.
  EXPECT_EQ(back->result.verification[1].check.fitPixels, 1.25);
  EXPECT_EQ(back->result.verification[0].check.fitPixels, 0.0);
}

// An observation's features keep their second words through the database; a feature without
// one, and a record written before they existed (no second_words), read kNoWord.
TEST(Store, FeaturesKeepTheirSecondWords) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("second-words");
  auto change = [&](std::uint64_t sequence, ObservationFeatures features) {
    MapChange c;
    c.observation.robot = c.place.creator = c.robot.name = "alpha";
    c.observation.sequence = sequence;
    c.observation.words = world.observation(0, static_cast<int>(sequence));
    c.observation.features = std::move(features);
    c.observation.result.decision = Decision::NewPlace;
    c.observation.result.placeCreator = "alpha";
    c.place.model = placeFromObservation(c.observation.words);
    c.robot.observations = sequence + 1;
    c.robot.state.hasCreated = true;
    return c;
  };
  const Observation z0 = world.observation(0, 0), z1 = world.observation(0, 1);
  ASSERT_GE(z0.size(), 2u);
  ASSERT_GE(z1.size(), 1u);
  const ObservationFeatures with{
      100, 80, {{z0[0], 1.0f, 2.0f, z0[1]}, {z0[1], 3.0f, 4.0f, kNoWord}}};
  const ObservationFeatures without{100, 80, {{z1[0], 5.0f, 6.0f, kNoWord}}};
  {
    auto store = PlaceStore::create(db, world.model);
    store->commit(change(0, with));
    store->commit(change(1, without));
  }
  const auto store = PlaceStore::open(db);
  EXPECT_EQ(store->findObservation("alpha", 0)->features, with);
  EXPECT_EQ(store->findObservation("alpha", 1)->features, without);
}

// Signatures are stored with their features, all or none per observation; a robot's near past
// with its state.
TEST(Store, FeaturesKeepTheirSignaturesAndRobotsTheirNearPast) {
  const StoreWorld world = storeWorld();
  const auto db = freshFolder("signatures");
  const Observation z0 = world.observation(0, 0), z1 = world.observation(0, 1);
  ASSERT_GE(z0.size(), 2u);
  ASSERT_GE(z1.size(), 1u);
  const ObservationFeatures signedFeatures{
      100,
      80,
      {{z0[0], 1.0f, 2.0f, z0[1], {1, 0xffffffffffffffffull}},
       {z0[1], 3.0f, 4.0f, kNoWord, {0x8000000000000000ull, 7}}},
      true};
  const ObservationFeatures unsignedFeatures{100, 80, {{z1[0], 5.0f, 6.0f, kNoWord}}};
  auto change = [&](std::uint64_t sequence, const Observation& z, ObservationFeatures features) {
    MapChange c;
    c.observation.robot = c.place.creator = c.robot.name = "alpha";
    c.observation.sequence = sequence;
    c.observation.words = z;
    c.observation.features = std::move(features);
    c.observation.result.decision = Decision::NewPlace;
    c.observation.result.place = static_cast<PlaceId>(sequence);
    c.observation.result.placeCreator = "alpha";
    c.place.model = placeFromObservation(z);
    c.robot.observations = sequence + 1;
    c.robot.lastSequence = sequence;
    c.robot.state.hasCreated = true;
    c.robot.state.lastCreated = static_cast<PlaceId>(sequence);
    c.robot.state.recent = {static_cast<PlaceId>(sequence)};
    c.robot.state.nearPast.assign(sequence + 1, 0);
    for (std::uint64_t k = 0; k <= sequence; ++k)
      c.robot.state.nearPast[k] = static_cast<PlaceId>(k);
    return c;
  };
  {
    auto store = PlaceStore::create(db, world.model);
    store->commit(change(0, z0, signedFeatures));
    store->commit(change(1, z1, unsignedFeatures));
  }
  const auto store = PlaceStore::open(db);
  const auto first = store->findObservation("alpha", 0);
  ASSERT_TRUE(first);
  EXPECT_TRUE(first->features.hasSignatures);
  EXPECT_EQ(first->features, signedFeatures);
  EXPECT_FALSE(store->findObservation("alpha", 1)->features.hasSignatures);
  EXPECT_EQ(store->findObservation("alpha", 1)->features, unsignedFeatures);
  const auto robot = store->findRobot("alpha");
  ASSERT_TRUE(robot);
  EXPECT_EQ(robot->state.nearPast, (std::vector<PlaceId>{0, 1}));
}

}  // namespace
}  // namespace fabmap
