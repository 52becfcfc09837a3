#include "fabmap/map_view.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "fabmap/persistent_map.hpp"

namespace fabmap {

namespace {

Percentiles percentilesOf(const std::deque<double>& window) {
  Percentiles p;
  p.samples = window.size();
  if (window.empty()) return p;
  std::vector<double> v(window.begin(), window.end());
  std::sort(v.begin(), v.end());
  // Nearest rank: the smallest value with at least q of the samples at or below it.
  auto rank = [&](double q) {
    const auto i = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
    return v[std::clamp<std::size_t>(i, 1, v.size()) - 1];
  };
  p.p50 = rank(0.50);
  p.p90 = rank(0.90);
  p.p99 = rank(0.99);
  p.max = v.back();
  return p;
}

void keepLast(std::deque<double>& window, double value, std::size_t limit) {
  window.push_back(value);
  if (window.size() > limit) window.pop_front();
}

}  // namespace

void LatencyHistogram::observe(double seconds) {
  ++count;
  sum += seconds;
  for (std::size_t i = 0; i < kBounds.size(); ++i)
    if (seconds <= kBounds[i]) ++counts[i];
}

MapView::MapView(std::string server, std::string database, std::string modelId,
                 std::uint32_t vocabularySize, std::uint32_t threads, std::string method,
                 std::size_t recent)
    : recentLimit_(recent) {
  state_.server = std::move(server);
  state_.version = "fabmap 0.1.0";
  state_.database = std::move(database);
  state_.modelId = std::move(modelId);
  state_.vocabularySize = vocabularySize;
  state_.threads = threads;
  state_.method = std::move(method);
}

std::optional<std::uint32_t> MapView::findRobot(const std::string& name, bool add) {
  if (auto it = robotIndex_.find(name); it != robotIndex_.end()) return it->second;
  if (!add || state_.robots.size() >= kMaxRobots) return std::nullopt;
  return robotIndex(name);
}

std::uint32_t MapView::robotIndex(const std::string& name) {
  auto [it, added] =
      robotIndex_.try_emplace(name, static_cast<std::uint32_t>(state_.robots.size()));
  if (added) state_.robots.push_back(RobotView{.name = name});
  return it->second;
}

std::uint32_t MapView::statusIndex(std::int32_t status) {
  auto [it, added] =
      statusIndex_.try_emplace(status, static_cast<std::uint32_t>(state_.repliesByStatus.size()));
  if (added) state_.repliesByStatus.emplace_back(wire::statusName(status), 0);
  return it->second;
}

void MapView::load(const PersistentMap& map) {
  const PlaceIndex& places = map.filter().places();
  for (PlaceId id = 0; id < places.size(); ++id) {
    state_.places.push_back({findRobot(map.filter().creatorOf(id), true).value_or(kOtherRobots),
                             places.observationCounts()[id],
                             static_cast<std::uint32_t>(places.wordsOf(id))});
  }
  // Observations come by robot, then sequence: each robot's own order, which is all an
  // edge needs (the place of that robot's previous observation).
  map.store().forEachObservation([&](const StoredObservation& o) {
    if (o.mode != Association::LoopClosure) return;
    const auto index = findRobot(o.robot, true);
    if (!index) return;  // beyond kMaxRobots: in the totals only
    RobotView& robot = state_.robots[*index];
    robot.lastSequence = std::max(robot.lastSequence, o.sequence);
    if (o.result.decision == Decision::NewPlace) {
      ++robot.newPlaces;
      robot.lastPlaceMade = o.result.place;
    } else if (o.result.decision == Decision::LoopClosure) {
      ++robot.loopClosures;
      state_.edges.push_back({*index, robot.lastPlace, o.result.place});
    }
    robot.lastPlace = o.result.place;
  });
}

void MapView::recordReply(const wire::ReplyMsg& r, std::uint64_t uptimeMs, bool changesMap,
                          double serverMs, std::uint32_t placeWords,
                          std::uint32_t placeObservations) {
  ++state_.replies;
  ++state_.repliesByStatus[statusIndex(r.status)].second;
  keepLast(serverWindow_, serverMs, kLatencyWindow);
  state_.serverSeconds.observe(serverMs / 1000.0);
  // A robot is shown once the server has answered it; error replies to names it never
  // answered (bad names, floods of made-up ones) count in the totals only.
  const auto index = findRobot(r.robot, r.status == wire::kOk);
  RobotView* robot = index ? &state_.robots[*index] : nullptr;
  if (robot) {
    ++robot->requests;
    robot->lastReplyUptimeMs = uptimeMs;
  }
  if (r.status != wire::kOk) {
    if (robot) ++robot->errors;
  } else if (r.repeated) {
    ++state_.repeats;
  } else {
    state_.hypotheses += r.hypotheses;
    state_.survivors += r.survivors;
    state_.raced += r.raced;
    keepLast(updateWindow_, r.computeMs, kLatencyWindow);
    state_.updateSeconds.observe(r.computeMs / 1000.0);
    if (!changesMap) {
      ++state_.localizations;
      if (robot) ++robot->localizations;
    } else if (r.decision == wire::kNewPlace) {
      ++state_.newPlaces;
      // Places are numbered in the order they are made: this is the next one.
      if (r.place == state_.places.size())
        state_.places.push_back({index.value_or(kOtherRobots), placeObservations, placeWords});
    } else if (r.decision == wire::kLoopClosure) {
      ++state_.loopClosures;
      state_.verifiedLoopClosures += r.verified;
      if (r.place < state_.places.size()) {
        PlaceView& p = state_.places.at(r.place);
        p.observations = placeObservations;
        p.words = placeWords;
      }
    }
    if (robot && changesMap) {
      robot->lastSequence = std::max(robot->lastSequence, r.sequence);
      if (r.decision == wire::kNewPlace) {
        ++robot->newPlaces;
        robot->lastPlaceMade = r.place;
      } else if (r.decision == wire::kLoopClosure) {
        ++robot->loopClosures;
        state_.edges.push_back({*index, robot->lastPlace, r.place});
      }
      robot->lastPlace = r.place;
    }
  }
  recent_.push_back({uptimeMs, serverMs, r});
  if (recent_.size() > recentLimit_) recent_.pop_front();
}

void MapView::setQueueDepth(const std::string& robot, std::size_t depth) {
  if (auto index = findRobot(robot, false))
    state_.robots[*index].queueDepth = static_cast<std::uint32_t>(depth);
}

void MapView::setTotals(std::uint64_t observations, std::uint64_t databaseBytes) {
  state_.observations = observations;
  state_.databaseBytes = databaseBytes;
}

std::shared_ptr<const ViewSnapshot> MapView::snapshot(std::uint64_t uptimeMs) {
  state_.uptimeMs = uptimeMs;
  if (history_.empty() || uptimeMs >= history_.back()->uptimeMs + 1000) {
    auto h = std::make_shared<HistoryPoint>(HistoryPoint{uptimeMs, {}});
    h->places.reserve(state_.robots.size());
    for (const RobotView& r : state_.robots)
      h->places.push_back(static_cast<std::uint32_t>(r.newPlaces));
    history_.push_back(std::move(h));
    if (history_.size() > kHistoryPoints) history_.pop_front();
  }
  auto s = std::make_shared<ViewSnapshot>(state_);
  s->recent.assign(recent_.begin(), recent_.end());
  s->history.assign(history_.begin(), history_.end());
  s->updateMs = percentilesOf(updateWindow_);
  s->serverMs = percentilesOf(serverWindow_);
  return s;
}

}  // namespace fabmap
