#pragma once
// Keys and checksummed Protobuf values of the place database (layout in idl/store.proto).

#include <cstdint>
#include <string>
#include <string_view>

#include "fabmap/place_store.hpp"
#include "store.pb.h"

namespace fabmap::records {

// Robot names key the observations table: non-empty, at most 64 bytes, no control bytes.
void validateRobotName(const std::string& name);

std::string placeKey(PlaceId id);
std::string observationKey(const std::string& robot, std::uint64_t sequence);
// The first observation key of `robot` (observations of a robot are contiguous).
std::string observationPrefix(const std::string& robot);
// "place 17", "observation (robot 'r1', sequence 5)", "robot 'r1'": for error messages.
std::string describeKey(std::string_view table, std::string_view key);

// The serialized message followed by its FNV-1a 64.
std::string seal(const google::protobuf::MessageLite& message);
// Checks the checksum and parses; throws StoreError naming the table and key.
void unseal(std::string_view table, std::string_view key, std::string_view value,
            google::protobuf::MessageLite& message);

proto::PlaceRecord toProto(const StoredPlace& place);
proto::ObservationRecord toProto(const StoredObservation& observation);
proto::RobotRecord toProto(const StoredRobot& robot);
proto::Mode toProto(Association mode);
proto::Decision toProto(Decision decision);

// These validate what they read and throw StoreError naming `where` on nonsense.
StoredPlace fromProto(const proto::PlaceRecord& r, std::uint32_t vocabularySize,
                      const std::string& where);
StoredObservation fromProto(const proto::ObservationRecord& r, std::uint32_t vocabularySize,
                            const std::string& where);
StoredRobot fromProto(const proto::RobotRecord& r, const std::string& where);

}  // namespace fabmap::records
