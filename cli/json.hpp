#pragma once
// The pieces of the JSON the commands write by hand (reports, `db stats --json`).

#include <fmt/format.h>

#include <cmath>
#include <string>

namespace fabmap::cli {

// A JSON string literal: quotes, backslashes and control characters escaped.
inline std::string jsonString(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (static_cast<unsigned char>(c) < 0x20) {
      out += fmt::format("\\u{:04x}", c);
      continue;
    }
    out += c;
  }
  return out + "\"";
}

// JSON has no infinities or NaN: such a value (a log-odds of +-inf: no rival, or no mass left
// on any place) is null.
inline std::string jsonNumber(double v) {
  return std::isfinite(v) ? fmt::format("{:.9g}", v) : "null";
}

}  // namespace fabmap::cli
