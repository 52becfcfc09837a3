#pragma once
// Model and filter parameters on the command line: every one optional, overriding what the
// model file holds (train stores them as the model's defaults).

#include <CLI/CLI.hpp>
#include <optional>
#include <string>

#include "fabmap/model_io.hpp"

namespace fabmap::cli {

struct ParameterOptions : ParameterOverrides {
  bool alwaysRaceFlag = false;
  bool noLeaderCutFlag = false;
  bool raceByVolumeFlag = false;

  void addTo(CLI::App& command);
  // Applies the options that were given; validates the result.
  ModelParameters applyTo(ModelParameters parameters) const;
};

}  // namespace fabmap::cli
