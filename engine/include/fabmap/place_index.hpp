#pragma once
// The exact sparse likelihood calculation (ALGORITHM.md section 4) over a growing set of
// places, with an inverted index from words to the places that contain them.
//
// For a place with m observations, the factor of every word it never saw depends on m
// alone, and for the all-absent observation the whole product is a per-m constant A(m).
// A query therefore costs, exactly:
//   per distinct m: A(m) corrected for the active words (present words and their children,
//     the only words whose factor differs from the all-absent observation);
//   per place: that base plus C_i, its own all-absent correction for the words it saw
//     (kept up to date when the place changes);
//   per active word: one correction per place in its postings list.
// No term is dropped: the result equals the dense calculation up to rounding.

#include <cstdint>
#include <map>
#include <span>
#include <vector>

#include "fabmap/observation_model.hpp"
#include "fabmap/place_model.hpp"
#include "fabmap/postings_list.hpp"
#include "fabmap/worker_pool.hpp"

namespace fabmap {

using PlaceId = std::uint32_t;

// A word whose factor for this observation differs from the all-absent observation's.
struct ActiveWord {
  WordId word;
  bool present;        // z_q
  bool parentPresent;  // z_parent(q); false for the root
};

// Present words and the absent children of present words, each once, in no fixed order.
// O(|z| + children of present words), independent of V (after a thread's first call, which
// allocates a bit per word). Throws Error for a word id >= V.
std::vector<ActiveWord> activeWords(const ObservationModel& model, const Observation& z);

class PlaceIndex {
 public:
  // `model` must outlive the index.
  explicit PlaceIndex(const ObservationModel& model);

  PlaceId add(PlaceModel place);
  // Adds `places` as ids size(), size() + 1, ...: the same index as adding them one by one,
  // built a word at a time (each postings list and histogram written in one run instead of
  // ~300 scattered appends per place: what a reload spends its time on). Every model is
  // checked before anything changes; an Error names the offending place's id. Returns the
  // first id.
  PlaceId add(std::span<const PlaceModel> places);
  // Loop closure: folds `z` into place `id`'s model and updates the index.
  void addObservation(PlaceId id, const Observation& z);

  std::size_t size() const { return counts_.size(); }
  // Place `id`'s model, unpacked from its compact form (postings_list.hpp).
  PlaceModel place(PlaceId id) const { return {observations_[id], counts_[id].unpack()}; }
  // Calls f(word, count) for each word place `id` saw, ascending, without unpacking it.
  template <typename F>
  void forEachWord(PlaceId id, F&& f) const {
    counts_[id].forEach(std::forward<F>(f));
  }
  std::size_t wordsOf(PlaceId id) const { return counts_[id].size(); }
  const ObservationModel& model() const { return model_; }

  // ln p(Z | L_i) for every place i, written to out[i] (out is resized). With a pool of
  // several threads a large map is cut into ranges of places, one per thread; every place's
  // sum is taken in the same order either way, so the result is the same to the bit.
  void logLikelihoods(const Observation& z, std::vector<double>& out,
                      WorkerPool* pool = nullptr) const;
  void logLikelihoods(std::span<const ActiveWord> active, std::vector<double>& out,
                      WorkerPool* pool = nullptr) const;

  // Bytes held by the place models, postings and per-place sums, for benchmarks (capacity,
  // not counting the allocator's own overhead).
  std::size_t memoryBytes() const;

  // --- What the bail-out search reads (kept up to date as places change). ---
  // How many places saw word q exactly n times in m observations (sorted by m, then n).
  struct WordBin {
    std::uint32_t m, n, places;
  };
  struct Group {
    std::uint32_t m;       // observations of its places
    std::uint32_t places;  // how many places have m observations
    double allAbsent;      // A(m) = sum_q ln p(z_q = 0 | z_p = 0, theta_q(m, 0))
  };

  // The places that saw word q, ascending, with n_q.
  const PostingsList& postings(WordId q) const { return postings_[q]; }
  std::size_t postingsVolume() const { return postingsVolume_; }  // sum of all lists' lengths
  // m of every place, compact: what a postings walk reads per entry.
  std::span<const std::uint32_t> observationCounts() const { return observations_; }
  std::span<const WordBin> histogram(WordId q) const { return histogram_[q]; }
  double placeCorrection(PlaceId id) const { return placeCorrection_[id]; }
  std::span<const double> placeCorrections() const { return placeCorrection_; }
  std::vector<Group> groups() const;  // groups with at least one place, by m
  // Every place was seen exactly once (m = 1): each word's histogram is then one bin, (1, 1).
  bool allSeenOnce() const {
    const auto it = groups_.find(1);
    return it != groups_.end() && it->second.places == size();
  }

 private:
  struct ObservationGroup {  // the places seen exactly m times
    double allAbsent = 0.0;
    std::uint32_t places = 0;
  };

  // C_i: the place's correction of the all-absent sum for the words it saw.
  double allAbsentCorrection(const PlaceModel& place) const;
  void checkPlace(const PlaceModel& place) const;  // throws Error
  void enterGroup(std::uint32_t m);
  void leaveGroup(std::uint32_t m);
  void insertPosting(WordId q, PlaceId id, std::uint32_t count);
  // The per-place arrays and the observation group of a place whose postings are in.
  void appendPerPlace(const PlaceModel& place);
  void changeBin(WordId q, std::uint32_t m, std::uint32_t n, int delta);
  // The pass over places [begin, end), given the per-m bases. `append`: `out` holds the places
  // before `begin` and has room for those up to `end`, which are appended tile by tile (one
  // write each; a resize first would zero a million values in memory). Else `out` holds them all.
  void logLikelihoodsOf(std::span<const ActiveWord> active,
                        const std::vector<std::pair<std::uint32_t, double>>& base, PlaceId begin,
                        PlaceId end, std::vector<double>& out, bool append) const;

  const ObservationModel& model_;
  std::vector<PackedCounts> counts_;         // per place: its word counts
  std::vector<std::uint32_t> observations_;  // per place: m
  std::vector<double> placeCorrection_;      // C_i
  std::vector<PostingsList> postings_;
  std::size_t postingsVolume_ = 0;
  std::vector<std::vector<WordBin>> histogram_;
  std::map<std::uint32_t, ObservationGroup> groups_;
};

}  // namespace fabmap
