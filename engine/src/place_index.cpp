#include "fabmap/place_index.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace fabmap {

std::vector<ActiveWord> activeWords(const ObservationModel& model, const Observation& z) {
  std::vector<ActiveWord> active;
  active.reserve(z.size() * 2);
  auto isPresent = [&z](WordId q) { return std::binary_search(z.begin(), z.end(), q); };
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
    : model_(model),
      postings_(model.vocabularySize()),
      histogram_(model.vocabularySize()),
      maxCorrection_(model.vocabularySize(), 0.0) {}

double PlaceIndex::absentCorrection(WordId q, std::uint32_t m, std::uint32_t n) const {
  return model_.termLog(q, false, false, m, n) - model_.termLog(q, false, false, m, 0);
}

std::pair<double, double> PlaceIndex::placeSums(const PlaceModel& place) const {
  const std::uint32_t m = place.observations;
  double correction = 0.0, deviation = 0.0;
  for (const auto& [q, n] : place.counts) {
    const double c = absentCorrection(q, m, n);
    correction += c;
    const double shift = m == 1 ? 0.0
                                : model_.termLog(q, false, false, model_.existence(q, m, 0)) -
                                      model_.termLog(q, false, false, model_.existence(q, 1, 0));
    deviation += (shift + c) * (shift + c) - shift * shift;
  }
  return {correction, deviation};
}

void PlaceIndex::enterGroup(std::uint32_t m) {
  auto [it, inserted] = groups_.try_emplace(m);
  if (inserted) {
    double sum = 0.0, squaredShift = 0.0, maxShift = 0.0;
    for (WordId q = 0; q < model_.vocabularySize(); ++q) {
      const double b = model_.termLog(q, false, false, model_.existence(q, m, 0));
      sum += b;
      if (m != 1) {
        const double shift = b - model_.termLog(q, false, false, model_.existence(q, 1, 0));
        squaredShift += shift * shift;
        maxShift = std::max(maxShift, std::abs(shift));
      }
    }
    it->second.allAbsent = sum;
    it->second.squaredShift = squaredShift;
    it->second.maxShift = maxShift;
  }
  ++it->second.places;
}

void PlaceIndex::leaveGroup(std::uint32_t m) {
  --groups_.at(m).places;
}

void PlaceIndex::changeBin(WordId q, std::uint32_t m, std::uint32_t n, int delta) {
  auto& bins = histogram_[q];
  auto it = std::find_if(bins.begin(), bins.end(),
                         [&](const WordBin& b) { return b.m == m && b.n == n; });
  if (it == bins.end()) {
    bins.push_back({m, n, 0});
    it = bins.end() - 1;
  }
  it->places = static_cast<std::uint32_t>(static_cast<int>(it->places) + delta);
  const bool binsChanged = it->places == 0 || it->places == static_cast<std::uint32_t>(delta);
  if (it->places == 0) bins.erase(it);
  if (!binsChanged) return;
  double largest = 0.0;
  for (const auto& b : bins) largest = std::max(largest, std::abs(absentCorrection(q, b.m, b.n)));
  sumSquaredMaxCorrection_ += largest * largest - maxCorrection_[q] * maxCorrection_[q];
  maxCorrection_[q] = largest;
  maxAbsCorrection_ = std::max(maxAbsCorrection_, largest);
}

std::vector<PlaceIndex::Group> PlaceIndex::groups() const {
  std::vector<Group> out;
  for (const auto& [m, g] : groups_)
    if (g.places > 0) out.push_back({m, g.places, g.allAbsent, g.squaredShift, g.maxShift});
  return out;
}

PlaceIndex::AbsentStatistics PlaceIndex::absentStatistics() const {
  AbsentStatistics s;
  s.sumSquaredDeviation = sumPlaceDeviation_;
  for (const auto& [m, g] : groups_) {
    s.sumSquaredDeviation += g.places * g.squaredShift;
    if (g.places > 0) s.maxShift = std::max(s.maxShift, g.maxShift);
  }
  s.sumSquaredDeviation = std::max(0.0, s.sumSquaredDeviation);
  s.maxAbsCorrection = maxAbsCorrection_;
  s.sumSquaredMaxCorrection = std::max(0.0, sumSquaredMaxCorrection_);
  return s;
}

void PlaceIndex::insertPosting(WordId q, PlaceId id, std::uint32_t count) {
  auto& list = postings_[q];
  auto it = std::lower_bound(list.begin(), list.end(), id,
                             [](const Posting& p, PlaceId place) { return p.place < place; });
  if (it != list.end() && it->place == id) {
    it->count = count;
  } else {
    list.insert(it, {id, count});
    ++postingsVolume_;
  }
}

PlaceId PlaceIndex::add(PlaceModel place) {
  const PlaceId id = static_cast<PlaceId>(places_.size());
  for (const auto& c : place.counts) {
    if (c.word >= model_.vocabularySize()) throw Error("place model: word id out of range");
  }
  for (const auto& c : place.counts) {
    insertPosting(c.word, id, c.count);
    changeBin(c.word, place.observations, c.count, +1);
  }
  enterGroup(place.observations);
  const auto [correction, deviation] = placeSums(place);
  placeCorrection_.push_back(correction);
  placeDeviation_.push_back(deviation);
  sumPlaceDeviation_ += deviation;
  observations_.push_back(place.observations);
  places_.push_back(std::move(place));
  return id;
}

void PlaceIndex::addObservation(PlaceId id, const Observation& z) {
  PlaceModel& place = places_.at(id);
  for (const auto& c : place.counts) changeBin(c.word, place.observations, c.count, -1);
  leaveGroup(place.observations);
  place.add(z);
  observations_[id] = place.observations;
  enterGroup(place.observations);
  for (WordId q : z) insertPosting(q, id, place.countOf(q));
  for (const auto& c : place.counts) changeBin(c.word, place.observations, c.count, +1);
  const auto [correction, deviation] = placeSums(place);
  placeCorrection_[id] = correction;
  sumPlaceDeviation_ += deviation - placeDeviation_[id];
  placeDeviation_[id] = deviation;
}

void PlaceIndex::logLikelihoods(const Observation& z, std::vector<double>& out) const {
  const auto active = activeWords(model_, z);
  logLikelihoods(active, out);
}

void PlaceIndex::logLikelihoods(std::span<const ActiveWord> active,
                                std::vector<double>& out) const {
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
  auto baseOf = [&base](std::uint32_t m) {
    if (base.size() == 1) return base.front().second;
    return std::lower_bound(base.begin(), base.end(), m,
                            [](const auto& b, std::uint32_t key) { return b.first < key; })
        ->second;
  };

  out.resize(places_.size());
  for (PlaceId i = 0; i < places_.size(); ++i)
    out[i] = baseOf(observations_[i]) + placeCorrection_[i];

  // Per active word, a correction for each place that saw the word. The correction depends
  // on (m, n) only, and nearly all postings share a few pairs: remember the last ones.
  struct Memo {
    std::uint32_t m, n;
    double value;
  };
  for (const auto& w : active) {
    std::array<Memo, 4> memo{};
    std::size_t memoSize = 0, memoNext = 0;
    for (const Posting& p : postings_[w.word]) {
      const std::uint32_t m = observations_[p.place];
      double correction = 0.0;
      bool found = false;
      for (std::size_t k = 0; k < memoSize; ++k) {
        if (memo[k].m == m && memo[k].n == p.count) {
          correction = memo[k].value;
          found = true;
          break;
        }
      }
      if (!found) {
        correction = model_.termLog(w.word, w.present, w.parentPresent, m, p.count) -
                     model_.termLog(w.word, w.present, w.parentPresent, m, 0) -
                     (model_.termLog(w.word, false, false, m, p.count) -
                      model_.termLog(w.word, false, false, m, 0));
        memo[memoNext] = {m, p.count, correction};
        memoNext = (memoNext + 1) % memo.size();
        memoSize = std::min(memoSize + 1, memo.size());
      }
      out[p.place] += correction;
    }
  }
}

std::size_t PlaceIndex::memoryBytes() const {
  std::size_t bytes = places_.size() * (sizeof(PlaceModel) + 2 * sizeof(double));
  for (const auto& p : places_) bytes += p.counts.capacity() * sizeof(WordCount);
  for (const auto& list : postings_) bytes += list.capacity() * sizeof(Posting);
  for (const auto& bins : histogram_) bytes += bins.capacity() * sizeof(WordBin);
  return bytes;
}

}  // namespace fabmap
