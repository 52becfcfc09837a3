#include "fabmap/dds.hpp"

#include <fmt/format.h>

#include <thread>

#include "fabmap.h"

namespace fabmap::dds {

dds_entity_t check(dds_entity_t rc, const std::string& what) {
  if (rc == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY)
    throw DdsError(
        fmt::format("{}: not allowed by DDS Security: the participant's signed "
                    "permissions (CYCLONEDDS_URI, deploy/security/) do not grant it",
                    what));
  if (rc < 0) throw DdsError(fmt::format("{}: {}", what, dds_strretcode(rc)));
  return rc;
}

namespace {

enum class Side { Topic, Writer, Reader };

void setTopicQos(const Qos& qos, TopicKind kind, Side side) {
  dds_qset_reliability(qos.get(), DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  switch (kind) {
    case TopicKind::Reply:
      // Replies come from one server at a time: a standby that takes over writes with a
      // higher strength, and a stale primary's replies are not read.
      dds_qset_ownership(qos.get(), DDS_OWNERSHIP_EXCLUSIVE);
      [[fallthrough]];
    case TopicKind::Observation:
    case TopicKind::Localize:
    case TopicKind::CatchUp:
      dds_qset_durability(qos.get(), DDS_DURABILITY_VOLATILE);
      dds_qset_history(qos.get(), DDS_HISTORY_KEEP_LAST, 64);
      break;
    case TopicKind::Log:
      // A standby must see every entry in order (a gap is caught up from the primary's
      // database); the writer keeps enough to repair losses without blocking the primary.
      dds_qset_durability(qos.get(), DDS_DURABILITY_VOLATILE);
      if (side == Side::Reader)
        dds_qset_history(qos.get(), DDS_HISTORY_KEEP_ALL, 0);
      else
        dds_qset_history(qos.get(), DDS_HISTORY_KEEP_LAST, 4096);
      break;
    case TopicKind::Vocabulary:
    case TopicKind::Status:
    case TopicKind::ServerState:
      dds_qset_durability(qos.get(), DDS_DURABILITY_TRANSIENT_LOCAL);
      dds_qset_history(qos.get(), DDS_HISTORY_KEEP_LAST, 1);
      break;
  }
}

}  // namespace

const char* topicName(TopicKind kind) {
  switch (kind) {
    case TopicKind::Observation:
      return "fabmap_observation";
    case TopicKind::Localize:
      return "fabmap_localize";
    case TopicKind::Reply:
      return "fabmap_reply";
    case TopicKind::Vocabulary:
      return "fabmap_vocabulary";
    case TopicKind::Status:
      return "fabmap_status";
    case TopicKind::ServerState:
      return "fabmap_server";
    case TopicKind::Log:
      return "fabmap_log";
    case TopicKind::CatchUp:
      return "fabmap_catchup";
  }
  return "?";
}

Endpoints::Endpoints(dds_domainid_t domain, const std::string& partition) {
  participant_ = Entity(check(dds_create_participant(domain, nullptr, nullptr),
                              fmt::format("cannot join DDS domain {}", domain)));
  Qos partitionQos;
  dds_qset_partition1(partitionQos.get(), partition.c_str());
  publisher_ = Entity(check(dds_create_publisher(participant_.get(), partitionQos.get(), nullptr),
                            "cannot create a DDS publisher"));
  subscriber_ = Entity(check(dds_create_subscriber(participant_.get(), partitionQos.get(), nullptr),
                             "cannot create a DDS subscriber"));
}

dds_entity_t Endpoints::topic(TopicKind kind) const {
  static_assert(static_cast<int>(TopicKind::CatchUp) + 1 == kTopicKinds);
  std::lock_guard lock(topicsMutex_);
  Entity& topic = topics_[static_cast<int>(kind)];
  if (topic.get() > 0) return topic.get();
  const dds_topic_descriptor_t* descriptor = nullptr;
  switch (kind) {
    case TopicKind::Observation:
    case TopicKind::Localize:
      descriptor = &fabmap_wire_Observation_desc;
      break;
    case TopicKind::Reply:
      descriptor = &fabmap_wire_Reply_desc;
      break;
    case TopicKind::Vocabulary:
      descriptor = &fabmap_wire_Vocabulary_desc;
      break;
    case TopicKind::Status:
      descriptor = &fabmap_wire_MapStatus_desc;
      break;
    case TopicKind::ServerState:
      descriptor = &fabmap_wire_ServerState_desc;
      break;
    case TopicKind::Log:
      descriptor = &fabmap_wire_LogEntry_desc;
      break;
    case TopicKind::CatchUp:
      descriptor = &fabmap_wire_CatchUpRequest_desc;
      break;
  }
  Qos qos;
  setTopicQos(qos, kind, Side::Topic);
  topic = Entity(
      check(dds_create_topic(participant_.get(), descriptor, topicName(kind), qos.get(), nullptr),
            fmt::format("cannot create topic {}", topicName(kind))));
  return topic.get();
}

Entity Endpoints::makeWriter(TopicKind kind, const QosAdjust& adjust) const {
  Qos qos;
  setTopicQos(qos, kind, Side::Writer);
  if (adjust) adjust(qos.get());
  return Entity(check(dds_create_writer(publisher_.get(), topic(kind), qos.get(), nullptr),
                      fmt::format("cannot create a writer for {}", topicName(kind))));
}

Entity Endpoints::makeReader(TopicKind kind, const QosAdjust& adjust) const {
  Qos qos;
  setTopicQos(qos, kind, Side::Reader);
  if (adjust) adjust(qos.get());
  return Entity(check(dds_create_reader(subscriber_.get(), topic(kind), qos.get(), nullptr),
                      fmt::format("cannot create a reader for {}", topicName(kind))));
}

bool waitForPublicationMatch(dds_entity_t writer, std::uint32_t count,
                             std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    dds_publication_matched_status_t status{};
    check(dds_get_publication_matched_status(writer, &status), "publication matched status");
    if (status.current_count >= count) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

bool waitForSubscriptionMatch(dds_entity_t reader, std::uint32_t count,
                              std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    dds_subscription_matched_status_t status{};
    check(dds_get_subscription_matched_status(reader, &status), "subscription matched status");
    if (status.current_count >= count) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace fabmap::dds
