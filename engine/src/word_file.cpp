#include "fabmap/word_file.hpp"

#include <fmt/format.h>
#include <charconv>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace fabmap {

namespace {

// Parses the unsigned integers of one line; throws on anything else.
std::vector<std::uint64_t> parseLine(const std::string& line, const std::string& where) {
  std::vector<std::uint64_t> values;
  const char* p = line.data();
  const char* end = p + line.size();
  while (p < end) {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
    if (p == end) break;
    std::uint64_t value = 0;
    auto [next, ec] = std::from_chars(p, end, value);
    if (ec != std::errc() || (next < end && *next != ' ' && *next != '\t' && *next != '\r')) {
      std::size_t len = 0;
      while (p + len < end && p[len] != ' ' && p[len] != '\t') ++len;
      throw Error(fmt::format("{}: '{}' is not a non-negative integer", where,
                              std::string(p, std::min<std::size_t>(len, 32))));
    }
    values.push_back(value);
    p = next;
  }
  return values;
}

}  // namespace

WordData readWordFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(fmt::format("cannot open word file '{}'", path));
  std::string line;
  if (!std::getline(in, line)) throw Error(fmt::format("word file '{}' is empty", path));
  const auto header = parseLine(line, fmt::format("{}:1", path));
  if (header.size() != 2 || header[0] == 0 || header[0] > 0xFFFFFFFFull) {
    throw Error(fmt::format(
        "{}:1: expected the header 'V N' (vocabulary size >= 1, number of observations)", path));
  }
  WordData data;
  data.vocabularySize = static_cast<std::uint32_t>(header[0]);
  const std::uint64_t n = header[1];
  data.observations.reserve(std::min<std::uint64_t>(n, 1u << 20));
  std::uint64_t lineNo = 1;
  while (data.observations.size() < n && std::getline(in, line)) {
    ++lineNo;
    const std::string where = fmt::format("{}:{}", path, lineNo);
    const auto values = parseLine(line, where);
    std::vector<WordId> words;
    words.reserve(values.size());
    for (std::uint64_t v : values) {
      if (v >= data.vocabularySize) {
        throw Error(
            fmt::format("{}: word id {} is out of range (V = {})", where, v, data.vocabularySize));
      }
      words.push_back(static_cast<WordId>(v));
    }
    data.observations.push_back(
        normalizedObservation(std::move(words), data.vocabularySize, where));
  }
  if (data.observations.size() < n) {
    throw Error(fmt::format("word file '{}' is truncated: header says {} observations, found {}",
                            path, n, data.observations.size()));
  }
  while (std::getline(in, line)) {
    ++lineNo;
    if (line.find_first_not_of(" \t\r") != std::string::npos) {
      throw Error(fmt::format("{}:{}: more observation lines than the {} the header announces",
                              path, lineNo, n));
    }
  }
  return data;
}

void writeWordFile(const std::string& path, const WordData& data) {
  std::ofstream out(path);
  if (!out) throw Error(fmt::format("cannot write word file '{}'", path));
  out << data.vocabularySize << ' ' << data.observations.size() << '\n';
  for (const auto& z : data.observations) {
    for (std::size_t i = 0; i < z.size(); ++i) out << (i ? " " : "") << z[i];
    out << '\n';
  }
  if (!out) throw Error(fmt::format("failed writing word file '{}'", path));
}

std::vector<ObservationFeatures> readFeatureFile(const std::string& path, const WordData& words) {
  std::ifstream in(path);
  if (!in) throw Error(fmt::format("cannot open feature file '{}'", path));
  std::string line;
  std::istringstream header;
  std::string magic;
  std::uint64_t version = 0, n = 0;
  if (std::getline(in, line)) {
    header.str(line);
    header >> magic >> version >> n;
  }
  if (magic != "fabmap-features" || version < 1 || version > 3 || header.fail()) {
    throw Error(fmt::format("{}:1: expected the header 'fabmap-features 3 N' (or 2 N, 1 N)", path));
  }
  if (n != words.observations.size()) {
    throw Error(fmt::format("{}:1: {} images, but the word file has {}", path, n,
                            words.observations.size()));
  }
  std::vector<ObservationFeatures> out;
  out.reserve(words.observations.size());
  for (std::size_t i = 0; i < n; ++i) {
    const std::string where = fmt::format("{}:{}", path, i + 2);
    if (!std::getline(in, line)) throw Error(fmt::format("{}: missing (file ends early)", where));
    std::istringstream fields(line);
    ObservationFeatures f;
    std::int64_t width = -1, height = -1;
    fields >> width >> height;
    if (fields.fail() || width < 0 || height < 0 || width > 65536 || height > 65536)
      throw Error(fmt::format("{}: expected 'WIDTH HEIGHT' (0..65536) first", where));
    f.width = static_cast<std::uint32_t>(width);
    f.height = static_cast<std::uint32_t>(height);
    // Token by token, each whole: "1.5" is not a word id (a stream would read 1, then .5).
    const std::size_t perFeature = version + 2;
    const char* layout = version == 3   ? "word second x y signature"
                         : version == 2 ? "word second x y"
                                        : "word x y";
    std::vector<std::string> tokens;
    for (std::string t; fields >> t;) tokens.push_back(std::move(t));
    if (tokens.size() % perFeature != 0)
      throw Error(fmt::format("{}: a feature needs '{}'", where, layout));
    auto integer = [&](const std::string& t, const char* what) {
      std::int64_t v = 0;
      const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
      if (ec != std::errc() || end != t.data() + t.size())
        throw Error(fmt::format("{}: {} '{}' is not an integer", where, what, t));
      return v;
    };
    auto real = [&](const std::string& t) {
      char* end = nullptr;
      const float v = std::strtof(t.c_str(), &end);
      if (t.empty() || end != t.c_str() + t.size())
        throw Error(fmt::format("{}: position '{}' is not a number", where, t));
      return v;
    };
    // A signature: 32 hex digits, bit b of the signature the b-th lowest; "-" for none (then for
    // every feature of the image).
    auto signature = [&](const std::string& t, bool& present) {
      Signature sig{};
      present = t != "-";
      if (!present) return sig;
      if (t.size() != 32)
        throw Error(fmt::format("{}: signature '{}' is not 32 hex digits (or '-')", where, t));
      for (int half = 0; half < 2; ++half) {
        const char* first = t.data() + (1 - half) * 16;
        const auto [end, ec] = std::from_chars(first, first + 16, sig[half], 16);
        if (ec != std::errc() || end != first + 16)
          throw Error(fmt::format("{}: signature '{}' is not 32 hex digits (or '-')", where, t));
      }
      return sig;
    };
    for (std::size_t k = 0; k < tokens.size(); k += perFeature) {
      const std::int64_t word = integer(tokens[k], "word id");
      const std::int64_t second = version >= 2 ? integer(tokens[k + 1], "second word id") : -1;
      const std::size_t at = version >= 2 ? 2 : 1;  // of x
      const float x = real(tokens[k + at]), y = real(tokens[k + at + 1]);
      bool present = false;
      const Signature sig = version == 3 ? signature(tokens[k + 4], present) : Signature{};
      if (k == 0) {
        f.hasSignatures = present;
      } else if (present != f.hasSignatures) {
        throw Error(fmt::format("{}: either every feature has a signature or none", where));
      }
      if (word < 0 || word > 0xFFFFFFFFll)
        throw Error(fmt::format("{}: word id {} is out of range", where, word));
      if (second < -1 || second >= 0xFFFFFFFFll)
        throw Error(
            fmt::format("{}: second word id {} is out of range (-1 = none)", where, second));
      f.features.push_back({static_cast<WordId>(word), x, y,
                            second < 0 ? kNoWord : static_cast<WordId>(second), sig});
    }
    validateFeatures(f, words.vocabularySize, 0, where);
    out.push_back(std::move(f));
  }
  return out;
}

void writeFeatureFile(const std::string& path, const std::vector<ObservationFeatures>& features) {
  std::ofstream out(path);
  if (!out) throw Error(fmt::format("cannot write feature file '{}'", path));
  out << "fabmap-features 3 " << features.size() << "\n";
  for (const auto& f : features) {
    out << f.width << ' ' << f.height;
    for (const auto& w : f.features) {
      out << fmt::format(" {} {} {} {} ", w.word,
                         w.second == kNoWord ? std::int64_t{-1} : std::int64_t{w.second}, w.x, w.y);
      if (f.hasSignatures)
        out << fmt::format("{:016x}{:016x}", w.signature[1], w.signature[0]);
      else
        out << '-';
    }
    out << '\n';
  }
  if (!out) throw Error(fmt::format("cannot write feature file '{}'", path));
}

}  // namespace fabmap
