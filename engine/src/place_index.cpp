#include "fabmap/place_index.hpp"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>

namespace fabmap {

std::vector<ActiveWord> activeWords(const ObservationModel& model, const Observation& z) {
  std::vector<ActiveWord> active;
  active.reserve(z.size() * 2);
  // A bit per word (a binary search of z per lookup costs a mispredicted branch per level),
  // in a buffer kept by the thread: only z's own bits are set, and cleared on the way out, so
  // a query costs O(|z|) whatever V.
  for (WordId q : z)
    if (q >= model.vocabularySize())
      throw Error(fmt::format("observation: word id {} is out of range (V = {})", q,
                              model.vocabularySize()));
  thread_local std::vector<std::uint64_t> present;
  if (present.size() < (model.vocabularySize() + 63) / 64)
    present.resize((model.vocabularySize() + 63) / 64, 0);
  struct Clear {
    const Observation& z;
    ~Clear() {
      for (WordId q : z) present[q / 64] = 0;
    }
  } clear{z};
  for (WordId q : z) present[q / 64] |= std::uint64_t{1} << (q % 64);
  auto isPresent = [](WordId q) { return (present[q / 64] >> (q % 64)) & 1; };
  for (WordId q : z) {
    active.push_back({q, true, q != model.root() && isPresent(model.parent(q))});
    // A child has one parent, so it is added at most once here.
    for (WordId child : model.children(q)) {
      if (!isPresent(child)) active.push_back({child, false, true});
    }
  }
  return active;
}

PlaceIndex::PlaceIndex(const ObservationModel& model)
    : model_(model), postings_(model.vocabularySize()), histogram_(model.vocabularySize()) {}

double PlaceIndex::allAbsentCorrection(const PlaceModel& place) const {
  const std::uint32_t m = place.observations;
  double sum = 0.0;
  for (const auto& [q, n] : place.counts) {
    sum += model_.termLog(q, false, false, m, n) - model_.termLog(q, false, false, m, 0);
  }
  return sum;
}

void PlaceIndex::checkPlace(const PlaceModel& place) const {
  for (std::size_t i = 0; i < place.counts.size(); ++i) {
    const auto& c = place.counts[i];
    if (c.word >= model_.vocabularySize()) {
      throw Error(fmt::format("place model: word id {} is out of range (V = {})", c.word,
                              model_.vocabularySize()));
    }
    if (i > 0 && c.word <= place.counts[i - 1].word) {
      throw Error(fmt::format("place model: words are not sorted and unique (at {})", c.word));
    }
    if (c.count == 0 || c.count > place.observations) {
      throw Error(fmt::format("place model: word {} has count {} with {} observations", c.word,
                              c.count, place.observations));
    }
  }
}

void PlaceIndex::enterGroup(std::uint32_t m) {
  auto [it, inserted] = groups_.try_emplace(m);
  if (inserted) {
    double sum = 0.0;
    for (WordId q = 0; q < model_.vocabularySize(); ++q)
      sum += model_.termLog(q, false, false, model_.existence(q, m, 0));
    it->second.allAbsent = sum;
  }
  ++it->second.places;
}

void PlaceIndex::leaveGroup(std::uint32_t m) {
  --groups_.at(m).places;
}

void PlaceIndex::changeBin(WordId q, std::uint32_t m, std::uint32_t n, int delta) {
  // Bins stay sorted by (m, n) so that the index is the same whatever order the places were
  // built in: a map reloaded from storage then sums its bail-out statistics in the same
  // order, and answers bit for bit like the map that was never closed.
  auto& bins = histogram_[q];
  auto it = std::lower_bound(bins.begin(), bins.end(), std::pair{m, n},
                             [](const WordBin& b, std::pair<std::uint32_t, std::uint32_t> key) {
                               return std::pair{b.m, b.n} < key;
                             });
  if (it == bins.end() || it->m != m || it->n != n) it = bins.insert(it, {m, n, 0});
  it->places = static_cast<std::uint32_t>(static_cast<int>(it->places) + delta);
  if (it->places == 0) bins.erase(it);
}

std::vector<PlaceIndex::Group> PlaceIndex::groups() const {
  std::vector<Group> out;
  for (const auto& [m, g] : groups_)
    if (g.places > 0) out.push_back({m, g.places, g.allAbsent});
  return out;
}

void PlaceIndex::insertPosting(WordId q, PlaceId id, std::uint32_t count) {
  if (postings_[q].set(id, count)) ++postingsVolume_;
}

PlaceId PlaceIndex::add(PlaceModel place) {
  const PlaceId id = static_cast<PlaceId>(counts_.size());
  checkPlace(place);
  for (const auto& c : place.counts) {
    insertPosting(c.word, id, c.count);
    changeBin(c.word, place.observations, c.count, +1);
  }
  appendPerPlace(place);
  return id;
}

void PlaceIndex::appendPerPlace(const PlaceModel& place) {
  enterGroup(place.observations);
  placeCorrection_.push_back(allAbsentCorrection(place));
  observations_.push_back(place.observations);
  counts_.emplace_back(place.counts);
}

PlaceId PlaceIndex::add(std::span<const PlaceModel> places) {
  const PlaceId first = static_cast<PlaceId>(counts_.size());
  for (std::size_t k = 0; k < places.size(); ++k) {
    try {
      checkPlace(places[k]);
    } catch (const Error& e) {
      throw Error(fmt::format("place {}: {}", first + k, e.what()));
    }
  }
  // Room first (growing geometrically), so that running out of memory changes less.
  auto room = [n = places.size()](auto& v) {
    if (v.capacity() < v.size() + n) v.reserve(std::max(v.size() + n, 2 * v.capacity()));
  };
  room(counts_);
  room(observations_);
  room(placeCorrection_);
  // A counting sort of the postings by word, then each word's run in place order.
  const std::size_t v = model_.vocabularySize();
  std::vector<std::size_t> start(v + 1, 0);
  for (const PlaceModel& p : places)
    for (const auto& c : p.counts) ++start[c.word + 1];
  for (std::size_t q = 0; q < v; ++q) start[q + 1] += start[q];
  struct Entry {
    PlaceId id;
    std::uint32_t m, n;
  };
  std::vector<Entry> entries(start[v]);
  {
    std::vector<std::size_t> next(start.begin(), start.end() - 1);
    for (std::size_t k = 0; k < places.size(); ++k)
      for (const auto& c : places[k].counts)
        entries[next[c.word]++] = {static_cast<PlaceId>(first + k), places[k].observations,
                                   c.count};
  }
  for (std::size_t q = 0; q < v; ++q) {
    for (std::size_t i = start[q]; i < start[q + 1]; ++i) {
      const Entry& e = entries[i];
      insertPosting(static_cast<WordId>(q), e.id, e.n);
      changeBin(static_cast<WordId>(q), e.m, e.n, +1);
    }
  }
  for (const PlaceModel& p : places) appendPerPlace(p);
  return first;
}

void PlaceIndex::addObservation(PlaceId id, const Observation& z) {
  validateObservation(z, model_.vocabularySize(), "observation folded into a place");
  if (id >= counts_.size()) throw Error(fmt::format("no place {} to fold an observation into", id));
  PlaceModel place = this->place(id);
  for (const auto& c : place.counts) changeBin(c.word, place.observations, c.count, -1);
  leaveGroup(place.observations);
  place.add(z);
  observations_[id] = place.observations;
  enterGroup(place.observations);
  for (WordId q : z) insertPosting(q, id, place.countOf(q));
  for (const auto& c : place.counts) changeBin(c.word, place.observations, c.count, +1);
  placeCorrection_[id] = allAbsentCorrection(place);
  counts_[id] = PackedCounts(place.counts);
}

void PlaceIndex::logLikelihoods(const Observation& z, std::vector<double>& out,
                                WorkerPool* pool) const {
  const auto active = activeWords(model_, z);
  logLikelihoods(active, out, pool);
}

void PlaceIndex::logLikelihoods(std::span<const ActiveWord> active, std::vector<double>& out,
                                WorkerPool* pool) const {
  // Base per distinct m: the all-absent sum corrected for the active words.
  std::vector<std::pair<std::uint32_t, double>> base;
  base.reserve(groups_.size());
  for (const auto& [m, group] : groups_) {
    if (group.places == 0) continue;
    double sum = group.allAbsent;
    for (const auto& w : active) {
      sum += model_.termLog(w.word, w.present, w.parentPresent, m, 0) -
             model_.termLog(w.word, false, false, m, 0);
    }
    base.emplace_back(m, sum);
  }
  const auto n = static_cast<PlaceId>(counts_.size());
  std::size_t work = n;
  for (const auto& w : active) work += postings_[w.word].size();
  const unsigned threads = pool ? pool->threads() : 1;
  if (threads < 2 || work < kWorkWorthSharing || n < 2 * threads) {
    out.clear();
    out.reserve(n);
    logLikelihoodsOf(active, base, 0, n, out, true);
    return;
  }
  out.resize(n);
  pool->run(threads, [&](std::size_t c) {
    const auto begin = static_cast<PlaceId>(static_cast<std::uint64_t>(n) * c / threads);
    const auto end = static_cast<PlaceId>(static_cast<std::uint64_t>(n) * (c + 1) / threads);
    logLikelihoodsOf(active, base, begin, end, out, false);
  });
}

void PlaceIndex::logLikelihoodsOf(std::span<const ActiveWord> active,
                                  const std::vector<std::pair<std::uint32_t, double>>& base,
                                  PlaceId begin, PlaceId end, std::vector<double>& out,
                                  bool append) const {
  auto baseOf = [&base](std::uint32_t m) {
    if (base.size() == 1) return base.front().second;
    return std::lower_bound(base.begin(), base.end(), m,
                            [](const auto& b, std::uint32_t key) { return b.first < key; })
        ->second;
  };

  // Per active word, a correction for each place that saw the word. It depends on the
  // place's (m, n) only, and the word's histogram lists every (m, n) its places have: the
  // corrections are computed once per bin. A word all of whose places share one bin (every
  // word of a map whose places were seen once) adds one constant and reads no m at all.
  // When every place was seen once that bin is (1, 1) and the histogram is not read: on a
  // small map each word's histogram is a cache miss, a large share of the query.
  const bool seenOnce = allSeenOnce();
  const WordBin once{1, 1, 0};
  auto binsOf = [&](WordId q) -> std::span<const WordBin> {
    if (!seenOnce) return histogram_[q];
    return postings_[q].empty() ? std::span<const WordBin>{} : std::span<const WordBin>{&once, 1};
  };
  std::vector<std::uint32_t> firstCorrection(active.size() + 1, 0);
  std::vector<double> corrections;
  corrections.reserve(seenOnce ? active.size() : 2 * active.size());
  std::vector<PostingsList::Cursor> cursors(active.size());
  for (std::size_t k = 0; k < active.size(); ++k) {
    const ActiveWord& w = active[k];
    firstCorrection[k] = static_cast<std::uint32_t>(corrections.size());
    for (const WordBin& b : binsOf(w.word)) {
      corrections.push_back(model_.termLog(w.word, w.present, w.parentPresent, b.m, b.n) -
                            model_.termLog(w.word, w.present, w.parentPresent, b.m, 0) -
                            (model_.termLog(w.word, false, false, b.m, b.n) -
                             model_.termLog(w.word, false, false, b.m, 0)));
    }
    if (begin > 0) cursors[k] = postings_[w.word].cursorAt(begin);
  }
  firstCorrection[active.size()] = static_cast<std::uint32_t>(corrections.size());
  assert(!append || (out.size() == begin && out.capacity() >= end));
  double* const sums = out.data();  // stable: `out` has room for every place up to `end`
  const std::uint32_t* const observations = observations_.data();
  // A large map is walked in tiles of places, every word's postings in a tile before the next
  // tile: the sums and m of a tile's places stay in cache instead of being fetched from memory
  // once per posting. Each place still sums its words in the same order. 65,536 places (512 KB
  // of sums, half this machine's L2) walked a million places 5% faster than 32,768 or 131,072
  // (bench, one run each: docs/BENCHMARKS.md).
  constexpr PlaceId kTile = 1 << 16;
  for (PlaceId tile = begin; tile < end; tile = tile + std::min(kTile, end - tile)) {
    const PlaceId tileEnd = tile + std::min(kTile, end - tile);
    // Each tile's sums start just before its walk, so that they are written while in cache
    // (a pass of their own wrote a million of them to memory and read them back).
    if (append) {
      for (PlaceId i = tile; i < tileEnd; ++i)
        out.push_back(baseOf(observations[i]) + placeCorrection_[i]);
    } else {
      for (PlaceId i = tile; i < tileEnd; ++i)
        sums[i] = baseOf(observations[i]) + placeCorrection_[i];
    }
    for (std::size_t k = 0; k < active.size(); ++k) {
      constexpr std::size_t kAhead = 4;
      if (k + kAhead < active.size())
        postings_[active[k + kAhead].word].prefetch(cursors[k + kAhead]);
      const double* const value = corrections.data() + firstCorrection[k];
      if (firstCorrection[k + 1] - firstCorrection[k] == 1) {
        const double only = value[0];
        postings_[active[k].word].walkPlaces(cursors[k], tileEnd,
                                             [&](PlaceId place)
                                                 FABMAP_INLINE_CALLBACK { sums[place] += only; });
        continue;
      }
      if (firstCorrection[k + 1] == firstCorrection[k]) continue;  // no place saw the word
      const auto& bins = histogram_[active[k].word];
      // The bin of the previous posting first (most share it), else a binary search: a
      // frequent word of a map with many revisits has many bins.
      std::size_t last = 0;
      auto binOf = [&bins](std::uint32_t m, std::uint32_t n) {
        const auto it =
            std::lower_bound(bins.begin(), bins.end(), std::pair{m, n},
                             [](const WordBin& b, std::pair<std::uint32_t, std::uint32_t> key) {
                               return std::pair{b.m, b.n} < key;
                             });
        assert(it != bins.end() && it->m == m && it->n == n);  // the histogram lists every bin
        return static_cast<std::size_t>(it - bins.begin());
      };
      postings_[active[k].word].walk(
          cursors[k], tileEnd, [&](PlaceId place, std::uint32_t count) FABMAP_INLINE_CALLBACK {
            const std::uint32_t m = observations[place];
            if (bins[last].m != m || bins[last].n != count) last = binOf(m, count);
            sums[place] += value[last];
          });
    }
  }
}

std::size_t PlaceIndex::memoryBytes() const {
  std::size_t bytes = counts_.capacity() * sizeof(PackedCounts) +
                      observations_.capacity() * sizeof(std::uint32_t) +
                      placeCorrection_.capacity() * sizeof(double);
  for (const auto& c : counts_) bytes += c.memoryBytes();
  for (const auto& list : postings_) bytes += sizeof(PostingsList) + list.memoryBytes();
  for (const auto& bins : histogram_) bytes += bins.capacity() * sizeof(WordBin);
  return bytes;
}

}  // namespace fabmap
