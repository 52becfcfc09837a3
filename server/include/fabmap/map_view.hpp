#pragma once
// What the web view (http_view.hpp) shows of a running map server.
//
// The worker thread owns a MapView and records every reply it sends into it; it publishes an
// immutable ViewSnapshot at most every `publishPeriod`. HTTP threads read snapshots only, so
// the page and the API never touch the map and never wait for the worker (the worker takes a
// lock only to swap one pointer).
//
// The per-place table and the loop-closure edges grow with the map; they are kept in chunks
// shared between the worker and the snapshots (copy-on-write), so a publication copies a few
// hundred pointers at a million places, not the tables.

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "fabmap/wire.hpp"

namespace fabmap {

class PersistentMap;

// A vector whose chunks are shared with its copies until written (copy-on-write). Only the
// owner of the original writes; copies are read, from any thread.
template <class T, std::size_t ChunkSize = 4096>
class ChunkedTable {
 public:
  std::size_t size() const { return size_; }
  const T& operator[](std::size_t i) const { return (*chunks_[i / ChunkSize])[i % ChunkSize]; }
  void push_back(const T& value) {
    if (size_ % ChunkSize == 0) {
      chunks_.push_back(std::make_shared<std::vector<T>>());
      chunks_.back()->reserve(ChunkSize);
    }
    writable(chunks_.size() - 1).push_back(value);
    ++size_;
  }
  T& at(std::size_t i) { return writable(i / ChunkSize)[i % ChunkSize]; }

 private:
  std::vector<T>& writable(std::size_t chunk) {
    // use_count() may be stale upwards while a reader drops its copy (one needless copy);
    // never downwards, because only the owner makes copies.
    if (chunks_[chunk].use_count() > 1) {
      chunks_[chunk] = std::make_shared<std::vector<T>>(*chunks_[chunk]);
    } else {
      // A reader's last release of this chunk (an acq_rel decrement) happens before the
      // write below: use_count() is a relaxed load, the fence orders it.
      std::atomic_thread_fence(std::memory_order_acquire);
    }
    return *chunks_[chunk];
  }
  std::vector<std::shared_ptr<std::vector<T>>> chunks_;
  std::size_t size_ = 0;
};

// Cumulative histogram in Prometheus' sense: counts[i] = observations <= bounds[i].
struct LatencyHistogram {
  // Seconds: 0.1 ms .. 5 s, the range of an update and of a round trip under load.
  static constexpr std::array<double, 14> kBounds{
      0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0};
  std::array<std::uint64_t, kBounds.size()> counts{};
  std::uint64_t count = 0;
  double sum = 0.0;
  void observe(double seconds);
};

struct PlaceView {
  std::uint32_t creator = 0;  // index into ViewSnapshot::robots, or kOtherRobots
  std::uint32_t observations = 0;
  std::uint32_t words = 0;  // distinct words of the place's model
};

inline constexpr std::uint32_t kNoPlace = 0xffffffffu;
// The creator of a place made by a robot the view does not show (MapView::kMaxRobots).
inline constexpr std::uint32_t kOtherRobots = 0xffffffffu;

// A loop closure: `robot`, whose previous observation made or closed on place `from`
// (kNoPlace for its first), observed place `to` again. Drawn as the robot's step from one
// place to the next, so a revisited stretch shows the path the robot took through it.
struct LoopEdge {
  std::uint32_t robot = 0;
  std::uint32_t from = kNoPlace;
  std::uint32_t to = 0;
};

struct RobotView {
  std::string name;
  std::uint64_t requests = 0, errors = 0, newPlaces = 0, loopClosures = 0, localizations = 0;
  std::uint64_t lastSequence = 0;
  std::uint64_t lastReplyUptimeMs = 0;  // 0: no reply since the server started
  std::uint32_t queueDepth = 0;
  std::uint32_t lastPlaceMade = kNoPlace;
  std::uint32_t lastPlace = kNoPlace;  // made or closed on by its last map-changing request
};

struct ReplyView {
  std::uint64_t uptimeMs = 0;  // when it was written
  double serverMs = 0.0;       // received to written
  wire::ReplyMsg reply;
};

// Places made per robot (index into robots) at one moment.
struct HistoryPoint {
  std::uint64_t uptimeMs = 0;
  std::vector<std::uint32_t> places;
};

struct Percentiles {
  double p50 = 0.0, p90 = 0.0, p99 = 0.0, max = 0.0;
  std::size_t samples = 0;
};

struct ViewSnapshot {
  std::string server, version, database, modelId;
  std::uint32_t vocabularySize = 0;
  std::uint64_t uptimeMs = 0, databaseBytes = 0, observations = 0;
  std::uint32_t threads = 1;
  std::string method;  // likelihood method: full | bailout | dense
  ChunkedTable<PlaceView> places;
  ChunkedTable<LoopEdge> edges;
  std::vector<RobotView> robots;
  std::vector<ReplyView> recent;                             // newest last
  std::vector<std::shared_ptr<const HistoryPoint>> history;  // shared between snapshots
  // Every reply written since the server started, by status name.
  std::vector<std::pair<std::string, std::uint64_t>> repliesByStatus;
  std::uint64_t replies = 0, loopClosures = 0, newPlaces = 0, localizations = 0, repeats = 0;
  std::uint64_t verifiedLoopClosures = 0, hypotheses = 0, survivors = 0, raced = 0;
  // Seconds: compute time of answered queries; arrival to reply written, of every reply.
  LatencyHistogram updateSeconds, serverSeconds;
  Percentiles updateMs, serverMs;  // over the last kLatencyWindow replies
};

class MapView {
 public:
  static constexpr std::size_t kLatencyWindow = 1024;
  static constexpr std::size_t kHistoryPoints = 600;
  // Robots shown one by one; replies of others (a fleet larger than this, or names that only
  // ever got error replies) count in the totals only.
  static constexpr std::size_t kMaxRobots = 1024;

  // `recent`: replies kept for /api/recent. The server's fixed facts go into every snapshot.
  MapView(std::string server, std::string database, std::string modelId,
          std::uint32_t vocabularySize, std::uint32_t threads, std::string method,
          std::size_t recent);

  // Rebuilds the places, edges and robots of a reopened map from its database.
  void load(const PersistentMap& map);

  // One reply the worker wrote at `uptimeMs`, to a map-changing request or not;
  // `placeWords` and `placeObservations` describe the place it made or updated (ignored
  // otherwise).
  void recordReply(const wire::ReplyMsg& reply, std::uint64_t uptimeMs, bool changesMap,
                   double serverMs, std::uint32_t placeWords, std::uint32_t placeObservations);
  void setQueueDepth(const std::string& robot, std::size_t depth);
  void setTotals(std::uint64_t observations, std::uint64_t databaseBytes);

  // A snapshot at `uptimeMs` (also appends a history point when the last is a second old).
  std::shared_ptr<const ViewSnapshot> snapshot(std::uint64_t uptimeMs);

 private:
  std::uint32_t robotIndex(const std::string& name);
  // The robot's index if it is shown or may be added now; nullopt otherwise.
  std::optional<std::uint32_t> findRobot(const std::string& name, bool add);
  std::uint32_t statusIndex(std::int32_t status);

  ViewSnapshot state_;  // recent/history/percentile windows are kept below
  std::unordered_map<std::string, std::uint32_t> robotIndex_;
  std::unordered_map<std::int32_t, std::uint32_t> statusIndex_;
  std::size_t recentLimit_;
  std::deque<ReplyView> recent_;
  std::deque<std::shared_ptr<const HistoryPoint>> history_;
  std::deque<double> updateWindow_, serverWindow_;
};

// The hand-off between the worker (publish) and HTTP threads (latest).
class SnapshotBox {
 public:
  void publish(std::shared_ptr<const ViewSnapshot> s) {
    {
      std::lock_guard lock(mutex_);
      latest_.swap(s);
    }
    // `s` now holds the previous snapshot: released here, outside the lock, so that a reader
    // never waits for its destruction.
  }
  std::shared_ptr<const ViewSnapshot> latest() const {
    std::lock_guard lock(mutex_);
    return latest_;
  }

 private:
  mutable std::mutex mutex_;
  std::shared_ptr<const ViewSnapshot> latest_;
};

}  // namespace fabmap
