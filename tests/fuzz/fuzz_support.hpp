#pragma once
// Shared by the libFuzzer targets: seeds written at start-up, and the small model world.
//
// Each target writes its seed inputs (valid samples of what it parses) into the folder named
// by FABMAP_FUZZ_SEEDS when that is set, from LLVMFuzzerInitialize: libFuzzer reads its corpus
// folders after that, so one command both seeds and fuzzes (tests/CMakeLists.txt).

#include <google/protobuf/stubs/logging.h>
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <span>
#include <string>
#include <string_view>

#include "store_support.hpp"

namespace fabmap::fuzz {

inline void writeSeed(const std::string& name, std::string_view bytes) {
  const char* dir = std::getenv("FABMAP_FUZZ_SEEDS");
  if (!dir || !*dir) return;
  std::filesystem::create_directories(dir);
  std::ofstream(std::filesystem::path(dir) / name, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

inline std::string_view view(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// Quiet logs: a fuzzer runs millions of inputs, most of them refused with a logged reason.
inline void quietLogs() {
  spdlog::set_level(spdlog::level::off);
  google::protobuf::SetLogHandler(nullptr);  // "invalid UTF-8 in a string field", per input
}

// The world of the storage tests (V = 400), built once per process.
inline const testing::StoreWorld& world() {
  static const testing::StoreWorld w = testing::storeWorld();
  return w;
}

}  // namespace fabmap::fuzz
