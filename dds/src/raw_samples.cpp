#include "fabmap/raw_samples.hpp"

#include <dds/ddsi/ddsi_serdata.h>
#include <dds/ddsi/ddsi_sertype.h>
#include <fmt/format.h>

#include <chrono>
#include <thread>

#include "samples.hpp"

namespace fabmap::wire {

namespace {

// A serdata reference, released on scope exit.
struct SerdataRef {
  ddsi_serdata* d = nullptr;
  ~SerdataRef() {
    if (d) ddsi_serdata_unref(d);
  }
};

}  // namespace

ObservationCodec::ObservationCodec(const dds::Endpoints& endpoints) {
  dds::Entity writer = endpoints.makeWriter(dds::TopicKind::Observation);
  dds::Entity reader = endpoints.makeReader(dds::TopicKind::Observation);
  ObservationMsg probe;
  probe.robot = "codec";
  write(writer.get(), probe);
  // Local delivery is synchronous in Cyclone, but wait a little in case it is not.
  for (int attempt = 0; attempt < 200 && !type_; ++attempt) {
    ddsi_serdata* sd = nullptr;
    dds_sample_info_t info;
    const dds_return_t n = dds_takecdr(reader.get(), &sd, 1, &info, DDS_ANY_STATE);
    if (n < 0) throw dds::DdsError(fmt::format("codec: take failed: {}", dds_strretcode(n)));
    if (n == 1) {
      type_ = ddsi_sertype_ref(sd->type);
      ddsi_serdata_unref(sd);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (!type_) throw dds::DdsError("codec: the probe sample did not arrive");
}

ObservationCodec::~ObservationCodec() {
  if (type_) ddsi_sertype_unref(type_);
}

std::vector<std::byte> ObservationCodec::encode(const ObservationMsg& m) const {
  const fabmap_wire_Observation s = toSample(m);
  SerdataRef sd{ddsi_serdata_from_sample(type_, SDK_DATA, &s)};
  if (!sd.d) throw dds::DdsError("codec: the observation cannot be serialized (over a bound?)");
  const std::uint32_t size = ddsi_serdata_size(sd.d);
  std::vector<std::byte> out(size);
  ddsi_serdata_to_ser(sd.d, 0, size, out.data());
  return out;
}

std::optional<ObservationMsg> ObservationCodec::decode(std::span<const std::byte> bytes) const {
  ddsrt_iovec_t iov;
  iov.iov_base = const_cast<std::byte*>(bytes.data());
  iov.iov_len = static_cast<ddsrt_iov_len_t>(bytes.size());
  SerdataRef sd{ddsi_serdata_from_ser_iov(type_, SDK_DATA, 1, &iov, bytes.size())};
  if (!sd.d) return std::nullopt;
  fabmap_wire_Observation s{};
  struct SampleContents {
    fabmap_wire_Observation* s;
    ~SampleContents() { dds_sample_free(s, &fabmap_wire_Observation_desc, DDS_FREE_CONTENTS); }
  } contents{&s};
  if (!ddsi_serdata_to_sample(sd.d, &s, nullptr, nullptr)) return std::nullopt;
  return fromSample(s);
}

}  // namespace fabmap::wire
