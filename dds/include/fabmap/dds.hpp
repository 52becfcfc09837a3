#pragma once
// RAII over the Cyclone DDS C API (Debian's cyclonedds-dev has no C++ binding), and the
// service's topics with their QoS (idl/fabmap.idl says which topic carries what).

#include <dds/dds.h>

#include <chrono>
#include <functional>
#include <mutex>
#include <string>
#include <utility>

#include "fabmap/types.hpp"

namespace fabmap::dds {

class DdsError : public Error {
 public:
  using Error::Error;
};

// Returns `rc` when it is not negative; otherwise throws DdsError("<what>: <reason>").
dds_entity_t check(dds_entity_t rc, const std::string& what);

// One DDS entity (participant, topic, reader, writer, waitset, condition); deleting it
// deletes its children.
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t handle) : handle_(handle) {}
  ~Entity() { reset(); }
  Entity(Entity&& other) noexcept : handle_(std::exchange(other.handle_, 0)) {}
  Entity& operator=(Entity&& other) noexcept {
    if (this != &other) {
      reset();
      handle_ = std::exchange(other.handle_, 0);
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;

  dds_entity_t get() const { return handle_; }
  void reset() {
    if (handle_ > 0) dds_delete(handle_);
    handle_ = 0;
  }

 private:
  dds_entity_t handle_ = 0;
};

class Qos {
 public:
  Qos() : qos_(dds_create_qos()) {}
  ~Qos() { dds_delete_qos(qos_); }
  Qos(const Qos&) = delete;
  Qos& operator=(const Qos&) = delete;
  dds_qos_t* get() const { return qos_; }

 private:
  dds_qos_t* qos_;
};

// Observation carries both modes; Localize carries localize-only requests, so that DDS
// Security permissions can let a robot ask where it is without letting it change the map
// (deploy/security/).
// ServerState, Log and CatchUp are between servers only (replication).
enum class TopicKind {
  Observation,
  Localize,
  Reply,
  Vocabulary,
  Status,
  ServerState,
  Log,
  CatchUp
};
inline constexpr int kTopicKinds = 8;
const char* topicName(TopicKind kind);

// The service's endpoints on one participant: a publisher and a subscriber in `partition`,
// and the topics, each created when first used (with DDS Security, creating a topic the
// participant's permissions do not name is refused). Readers and writers get the topic's QoS:
//   observation, localize, reply: reliable, volatile, keep last 64 per instance (robot);
//     reply has EXCLUSIVE ownership (the strongest live writer of a robot's replies is read)
//   vocabulary, status, server state: reliable, transient-local, keep last 1 (late joiners
//     get the last)
//   log: reliable, volatile, writers keep the last 4096, readers keep all
//   catch-up: reliable, volatile, keep last 64
// `adjust` may add to the QoS (a writer's ownership strength, its liveliness lease).
class Endpoints {
 public:
  Endpoints(dds_domainid_t domain, const std::string& partition);

  dds_entity_t participant() const { return participant_.get(); }
  using QosAdjust = std::function<void(dds_qos_t*)>;
  Entity makeWriter(TopicKind kind, const QosAdjust& adjust = {}) const;
  Entity makeReader(TopicKind kind, const QosAdjust& adjust = {}) const;

 private:
  dds_entity_t topic(TopicKind kind) const;
  Entity participant_, publisher_, subscriber_;
  mutable std::mutex topicsMutex_;  // makeWriter/makeReader may be called from any thread
  mutable Entity topics_[kTopicKinds];
};

// Waits until `writer` matches at least `count` readers (or `reader` matches writers);
// false on timeout.
bool waitForPublicationMatch(dds_entity_t writer, std::uint32_t count,
                             std::chrono::milliseconds timeout);
bool waitForSubscriptionMatch(dds_entity_t reader, std::uint32_t count,
                              std::chrono::milliseconds timeout);

// Copies into a fixed-size C string field, truncating (bounded IDL strings).
template <std::size_t N>
void copyString(char (&field)[N], const std::string& value) {
  const std::size_t n = std::min(value.size(), N - 1);
  value.copy(field, n);
  field[n] = '\0';
}

template <std::size_t N>
std::string readString(const char (&field)[N]) {
  std::size_t n = 0;
  while (n < N && field[n] != '\0') ++n;
  return std::string(field, n);
}

}  // namespace fabmap::dds
