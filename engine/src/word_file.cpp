#include "fabmap/word_file.hpp"

#include <fmt/format.h>
#include <charconv>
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
  if (magic != "fabmap-features" || version != 1 || header.fail()) {
    throw Error(fmt::format("{}:1: expected the header 'fabmap-features 1 N'", path));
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
    std::int64_t word = 0;
    float x = 0, y = 0;
    while (fields >> word) {
      if (!(fields >> x >> y)) throw Error(fmt::format("{}: a feature needs 'word x y'", where));
      if (word < 0 || word > 0xFFFFFFFFll)
        throw Error(fmt::format("{}: word id {} is out of range", where, word));
      f.features.push_back({static_cast<WordId>(word), x, y});
    }
    if (!fields.eof()) throw Error(fmt::format("{}: not a number among the features", where));
    validateFeatures(f, words.observations[i], words.vocabularySize, 0, where);
    out.push_back(std::move(f));
  }
  return out;
}

void writeFeatureFile(const std::string& path, const std::vector<ObservationFeatures>& features) {
  std::ofstream out(path);
  if (!out) throw Error(fmt::format("cannot write feature file '{}'", path));
  out << "fabmap-features 1 " << features.size() << "\n";
  for (const auto& f : features) {
    out << f.width << ' ' << f.height;
    for (const auto& w : f.features) out << fmt::format(" {} {} {}", w.word, w.x, w.y);
    out << '\n';
  }
  if (!out) throw Error(fmt::format("cannot write feature file '{}'", path));
}

}  // namespace fabmap
