#pragma once
// Conversions between the wire's requests and the engine's values, shared by the server's
// request path and its replication (a log entry carries the request as the robot sent it).

#include "fabmap/place_store.hpp"
#include "fabmap/wire.hpp"

namespace fabmap {

inline ObservationFeatures featuresOf(const wire::ObservationMsg& m) {
  ObservationFeatures f;
  if (m.features.empty()) return f;
  f.width = m.imageWidth;
  f.height = m.imageHeight;
  f.features.reserve(m.features.size());
  for (const auto& w : m.features)
    f.features.push_back({w.word, w.x, w.y, w.secondWord, {w.signatureLow, w.signatureHigh}});
  f.hasSignatures = m.signatures;
  return f;
}

}  // namespace fabmap
