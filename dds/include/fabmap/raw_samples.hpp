#pragma once
// Observation samples as raw bytes: the serialized form (CDR with its 4-byte encapsulation
// header) that an RTPS DATA submessage carries. Decoding uses Cyclone's own deserializer
// for the type (ddsi_serdata_from_ser_iov, which validates the bytes as the receive path's
// ddsi_serdata_from_ser does, then ddsi_serdata_to_sample), so what a hostile peer can put
// in a sample can be replayed here without a network: the fuzzer of the request handler
// (tests/fuzz) is built on it.

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "fabmap/dds.hpp"
#include "fabmap/wire.hpp"

struct ddsi_sertype;

namespace fabmap::wire {

class ObservationCodec {
 public:
  // Cyclone gives no public handle on a topic's type in 0.10, so the codec writes one sample
  // to a reader of its own on `endpoints` and keeps the type the sample carries. The type
  // belongs to that participant's domain: destroy the codec before `endpoints`.
  explicit ObservationCodec(const dds::Endpoints& endpoints);
  ~ObservationCodec();
  ObservationCodec(const ObservationCodec&) = delete;
  ObservationCodec& operator=(const ObservationCodec&) = delete;

  std::vector<std::byte> encode(const ObservationMsg& m) const;
  // nullopt when Cyclone refuses the bytes (as a reader drops such a sample).
  std::optional<ObservationMsg> decode(std::span<const std::byte> bytes) const;

 private:
  ddsi_sertype* type_ = nullptr;
};

}  // namespace fabmap::wire
