// The web view's model without HTTP: snapshots do not change when the worker goes on
// writing (copy-on-write chunks), replies are counted and drawn as the robots saw them, and
// the renderings are well-formed (Prometheus text checked line by line, JSON escaping).

#include <gtest/gtest.h>

#include <regex>
#include <sstream>

#include "fabmap/http_view.hpp"
#include "fabmap/map_view.hpp"

namespace fabmap {
namespace {

wire::ReplyMsg okReply(const std::string& robot, std::uint64_t sequence, std::uint8_t decision,
                       std::uint32_t place) {
  wire::ReplyMsg r;
  r.robot = robot;
  r.sequence = sequence;
  r.status = wire::kOk;
  r.decision = decision;
  r.place = place;
  r.hasBest = true;
  r.bestPlace = place;
  r.bestPosterior = 0.5;
  r.newPlaceProbability = 0.25;
  r.top = {{place, 0.5}};
  r.hypotheses = 10;
  r.survivors = 3;
  r.computeMs = 1.5;
  return r;
}

TEST(ChunkedTable, ASnapshotKeepsItsValuesWhileTheOwnerWrites) {
  ChunkedTable<int, 4> table;
  for (int i = 0; i < 10; ++i) table.push_back(i);
  const ChunkedTable<int, 4> snapshot = table;
  for (int i = 0; i < 10; ++i) table.at(i) = 100 + i;  // every chunk, shared ones included
  for (int i = 10; i < 20; ++i) table.push_back(i);
  ASSERT_EQ(snapshot.size(), 10u);
  for (int i = 0; i < 10; ++i) EXPECT_EQ(snapshot[i], i);
  ASSERT_EQ(table.size(), 20u);
  for (int i = 0; i < 10; ++i) EXPECT_EQ(table[i], 100 + i);
  for (int i = 10; i < 20; ++i) EXPECT_EQ(table[i], i);
}

TEST(MapView, CountsRepliesAndDrawsEachRobotsSteps) {
  MapView view("srv", "/db", "00ff", 400, 2, "bailout", 3);
  view.recordReply(okReply("a", 0, wire::kNewPlace, 0), 0, true, 2.0, 12, 1);
  view.recordReply(okReply("a", 1, wire::kNewPlace, 1), 0, true, 2.0, 11, 1);
  const auto before = view.snapshot(1000);
  view.recordReply(okReply("b", 0, wire::kLoopClosure, 0), 0, true, 3.0, 15, 2);
  view.recordReply(okReply("b", 1, wire::kLoopClosure, 1), 0, true, 3.0, 14, 2);
  view.recordReply(okReply("b", 2, wire::kNewPlace, 2), 0, true, 3.0, 9, 1);
  view.recordReply(okReply("a", 2, wire::kNewPlace, 0), 0, false, 1.0, 0, 0);  // localize only
  wire::ReplyMsg busy;
  busy.robot = "b";
  busy.sequence = 3;
  busy.status = wire::kBusy;
  busy.message = "queue full";
  view.recordReply(busy, 0, true, 0.1, 0, 0);
  view.setQueueDepth("b", 5);
  const auto s = view.snapshot(2500);

  // The earlier snapshot is as it was.
  EXPECT_EQ(before->places.size(), 2u);
  EXPECT_EQ(before->edges.size(), 0u);
  EXPECT_EQ(before->replies, 2u);

  EXPECT_EQ(s->replies, 7u);
  EXPECT_EQ(s->newPlaces, 3u);
  EXPECT_EQ(s->loopClosures, 2u);
  EXPECT_EQ(s->localizations, 1u);
  ASSERT_EQ(s->places.size(), 3u);
  EXPECT_EQ(s->places[0].observations, 2u);
  EXPECT_EQ(s->places[0].words, 15u);
  EXPECT_EQ(s->places[2].creator, 1u);
  // b's first observation closed on place 0 (it had been nowhere), then it stepped 0 -> 1.
  ASSERT_EQ(s->edges.size(), 2u);
  EXPECT_EQ(s->edges[0].from, kNoPlace);
  EXPECT_EQ(s->edges[0].to, 0u);
  EXPECT_EQ(s->edges[1].from, 0u);
  EXPECT_EQ(s->edges[1].to, 1u);
  ASSERT_EQ(s->recent.size(), 3u);  // the configured `recent`
  EXPECT_EQ(s->recent.back().reply.status, wire::kBusy);
  EXPECT_EQ(s->robots[1].queueDepth, 5u);
  EXPECT_EQ(s->robots[1].errors, 1u);
  EXPECT_EQ(s->updateSeconds.count, 6u);  // answered queries, not the busy reply
  EXPECT_EQ(s->serverSeconds.count, 7u);
  EXPECT_EQ(s->serverMs.samples, 7u);

  const std::string place = placeJson(*s, 0).value();
  EXPECT_NE(place.find("\"loop_closures\":[{\"robot\":\"b\",\"direction\":\"revisited\","
                       "\"from\":null},{\"robot\":\"b\",\"direction\":\"revisiting\",\"to\":1}]"),
            std::string::npos)
      << place;
  EXPECT_FALSE(placeJson(*s, 3).has_value());
  const std::string graph = graphJson(*s, 2);  // the last two places only
  EXPECT_NE(graph.find("\"first\":1"), std::string::npos) << graph;
  EXPECT_NE(graph.find("\"edges\":[]"), std::string::npos) << graph;  // both touch place 0
}

TEST(MapView, MetricsAreValidPrometheusText) {
  MapView view("srv \"quoted\"\\", "/db", "00ff", 400, 1, "full", 10);
  view.recordReply(okReply("a", 0, wire::kNewPlace, 0), 0, true, 2.0, 12, 1);
  const std::string text = metricsText(*view.snapshot(10));
  // Every line is a comment (# HELP / # TYPE) or name{labels} value, label values escaped.
  const std::regex sample(
      R"(^[a-zA-Z_:][a-zA-Z0-9_:]*(\{([a-zA-Z_][a-zA-Z0-9_]*="([^"\\\n]|\\[\\"n])*",?)*\})? [-+0-9.eEInfa]+$)");
  const std::regex comment(R"(^# (HELP|TYPE) [a-zA-Z_:][a-zA-Z0-9_:]* .+$)");
  std::istringstream in(text);
  std::size_t samples = 0;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind('#', 0) == 0) {
      EXPECT_TRUE(std::regex_match(line, comment)) << line;
    } else {
      EXPECT_TRUE(std::regex_match(line, sample)) << line;
      ++samples;
    }
  }
  EXPECT_GT(samples, 40u);
  EXPECT_NE(text.find(R"(server="srv \"quoted\"\\")"), std::string::npos);
  EXPECT_NE(text.find("fabmap_update_seconds_bucket{le=\"+Inf\"} 1\n"), std::string::npos);
  EXPECT_NE(text.find("fabmap_update_seconds_bucket{le=\"0.001\"} 0\n"), std::string::npos);
  EXPECT_NE(text.find("fabmap_update_seconds_bucket{le=\"0.0025\"} 1\n"), std::string::npos);
}

TEST(MapView, JsonEscapesWhatItQuotes) {
  MapView view("line\nbreak \"and\" \\ tab\t\x01", "/db", "00ff", 400, 1, "full", 10);
  const std::string s = statusJson(*view.snapshot(0));
  EXPECT_NE(s.find(R"("server":"line\nbreak \"and\" \\ tab\t\u0001")"), std::string::npos) << s;
}

TEST(MapView, NamesItNeverAnsweredAreNotShown) {
  MapView view("srv", "/db", "00ff", 400, 1, "full", 10);
  wire::ReplyMsg bad;
  bad.robot = "ghost";
  bad.status = wire::kWrongVocabulary;
  for (int i = 0; i < 100; ++i) view.recordReply(bad, 0, true, 0.1, 0, 0);
  view.setQueueDepth("ghost", 3);
  view.recordReply(okReply("a", 0, wire::kNewPlace, 0), 0, true, 1.0, 5, 1);
  const auto s = view.snapshot(10);
  ASSERT_EQ(s->robots.size(), 1u);
  EXPECT_EQ(s->robots[0].name, "a");
  EXPECT_EQ(s->replies, 101u);
  EXPECT_EQ(metricsText(*s).find("ghost"), std::string::npos);
  EXPECT_NE(metricsText(*s).find("fabmap_replies_total{status=\"wrong-vocabulary\"} 100"),
            std::string::npos);
}

TEST(MapView, InvalidUtf8IsReplacedNotPassedOn) {
  MapView view("bad \xff name \xc3", "/db", "00ff", 400, 1, "full", 10);
  const auto s = view.snapshot(0);
  EXPECT_NE(statusJson(*s).find("\"server\":\"bad \xEF\xBF\xBD name \xEF\xBF\xBD\""),
            std::string::npos)
      << statusJson(*s);
  EXPECT_NE(metricsText(*s).find("server=\"bad \xEF\xBF\xBD name \xEF\xBF\xBD\""),
            std::string::npos);
}

TEST(HttpView, TokensCompareWholly) {
  EXPECT_TRUE(constantTimeEqual("Bearer abcdefghijklmnop", "Bearer abcdefghijklmnop"));
  EXPECT_FALSE(constantTimeEqual("Bearer abcdefghijklmnop", "Bearer abcdefghijklmnoq"));
  EXPECT_FALSE(constantTimeEqual("Bearer abcdefghijklmnop", "Bearer abcdefghijklmno"));
  EXPECT_FALSE(constantTimeEqual("", "Bearer abcdefghijklmnop"));
  EXPECT_FALSE(constantTimeEqual(std::string("Bearer abc\0def", 14), "Bearer abc"));
}

}  // namespace
}  // namespace fabmap
