#pragma once
// Conversions between the idlc-generated C samples and the C++ messages (private to dds/).

#include "fabmap.h"
#include "fabmap/wire.hpp"

namespace fabmap::wire {

ObservationMsg fromSample(const fabmap_wire_Observation& s);
// The sample borrows m.words: it is valid while `m` is.
fabmap_wire_Observation toSample(const ObservationMsg& m);

}  // namespace fabmap::wire
