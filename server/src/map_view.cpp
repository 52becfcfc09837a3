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
    const PlaceModel& p = places.place(id);
    state_.places.push_back({robotIndex(map.filter().creatorOf(id)), p.observations,
                             static_cast<std::uint32_t>(p.counts.size())});
  }
  // Observations come by robot, then sequence: each robot's own order, which is all an
  // edge needs (the place of that robot's previous observation).
  map.store().forEachObservation([&](const StoredObservation& o) {
    if (o.mode != Association::LoopClosure) return;
    RobotView& robot = state_.robots[robotIndex(o.robot)];
    const auto index = robotIndex_.at(o.robot);
    robot.lastSequence = std::max(robot.lastSequence, o.sequence);
    if (o.result.decision == Decision::NewPlace) {
      ++robot.newPlaces;
      robot.lastPlaceMade = o.result.place;
    } else if (o.result.decision == Decision::LoopClosure) {
      ++robot.loopClosures;
      state_.edges.push_back({index, robot.lastPlace, o.result.place});
    }
    robot.lastPlace = o.result.place;
  });
}

void MapView::recordReply(const wire::ReplyMsg& r, bool changesMap, double serverMs,
                          std::uint32_t placeWords, std::uint32_t placeObservations) {
  const std::uint32_t index = robotIndex(r.robot);
  RobotView& robot = state_.robots[index];
  ++robot.requests;
  ++state_.replies;
  ++state_.repliesByStatus[statusIndex(r.status)].second;
  keepLast(serverWindow_, serverMs, kLatencyWindow);
  state_.serverSeconds.observe(serverMs / 1000.0);
  if (r.status != wire::kOk) {
    ++robot.errors;
  } else if (r.repeated) {
    ++state_.repeats;
  } else {
    robot.lastSequence = std::max(robot.lastSequence, r.sequence);
    state_.hypotheses += r.hypotheses;
    state_.survivors += r.survivors;
    state_.raced += r.raced;
    keepLast(updateWindow_, r.computeMs, kLatencyWindow);
    state_.updateSeconds.observe(r.computeMs / 1000.0);
    if (!changesMap) {
      ++robot.localizations;
      ++state_.localizations;
    } else if (r.decision == wire::kNewPlace) {
      ++robot.newPlaces;
      ++state_.newPlaces;
      robot.lastPlaceMade = r.place;
      // Places are numbered in the order they are made: this is the next one.
      if (r.place == state_.places.size())
        state_.places.push_back({index, placeObservations, placeWords});
      robot.lastPlace = r.place;
    } else if (r.decision == wire::kLoopClosure) {
      ++robot.loopClosures;
      ++state_.loopClosures;
      state_.verifiedLoopClosures += r.verified;
      state_.edges.push_back({index, robot.lastPlace, r.place});
      if (r.place < state_.places.size()) {
        PlaceView& p = state_.places.at(r.place);
        p.observations = placeObservations;
        p.words = placeWords;
      }
      robot.lastPlace = r.place;
    }
  }
  recent_.push_back({0, serverMs, r});
  if (recent_.size() > recentLimit_) recent_.pop_front();
  pendingStamps_.push_back(index);
}

void MapView::setQueueDepth(const std::string& robot, std::size_t depth) {
  state_.robots[robotIndex(robot)].queueDepth = static_cast<std::uint32_t>(depth);
}

void MapView::setTotals(std::uint64_t observations, std::uint64_t databaseBytes) {
  state_.observations = observations;
  state_.databaseBytes = databaseBytes;
}

std::shared_ptr<const ViewSnapshot> MapView::snapshot(std::uint64_t uptimeMs) {
  // Replies recorded since the last snapshot are stamped with this snapshot's time: the
  // worker publishes every 100 ms or so, finer than the page shows.
  for (std::uint32_t index : pendingStamps_) state_.robots[index].lastReplyUptimeMs = uptimeMs;
  pendingStamps_.clear();
  for (auto it = recent_.rbegin(); it != recent_.rend() && it->uptimeMs == 0; ++it)
    it->uptimeMs = uptimeMs;
  state_.uptimeMs = uptimeMs;
  if (history_.empty() || uptimeMs >= history_.back().uptimeMs + 1000) {
    HistoryPoint h{uptimeMs, {}};
    h.places.reserve(state_.robots.size());
    for (const RobotView& r : state_.robots)
      h.places.push_back(static_cast<std::uint32_t>(r.newPlaces));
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
