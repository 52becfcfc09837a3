#pragma once
// The recursive Bayes filter over places (ALGORITHM.md section 5): motion-model prior per
// robot, new-place likelihood by sampling or mean field, normalisation, data association.

#include <cstdint>
#include <deque>
#include <functional>
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "fabmap/bailout_search.hpp"
#include "fabmap/dense_likelihood.hpp"
#include "fabmap/geometric_verification.hpp"
#include "fabmap/observation_model.hpp"
#include "fabmap/place_index.hpp"

namespace fabmap {

enum class NewPlaceMethod {
  Sampling,   // mean of p(Z | L_s) over place models made from single training observations
  MeanField,  // p(Z | L_avg), L_avg the place with no observations (existence = prior)
};
NewPlaceMethod parseNewPlaceMethod(const std::string& name);  // "sampling" | "mean-field"
std::string toString(NewPlaceMethod method);

// How p(Z | L) is computed for the hypotheses.
enum class LikelihoodMethod {
  Dense,    // every word of every hypothesis: the paper's baseline
  Full,     // the exact sparse calculation (PlaceIndex): same numbers, far less work
  Bailout,  // the probabilistic bail-out (BailoutSearch) on top of the sparse calculation
};
LikelihoodMethod parseLikelihoodMethod(const std::string& name);  // "dense" | "full" | "bailout"
std::string toString(LikelihoodMethod method);

enum class Association {
  LoopClosure,     // update the best place when its posterior >= loopThreshold (with a
                   // verifier: a top candidate that passes, when the posterior of a revisit
                   // reaches the verifier's gate threshold), else add
  AlwaysNewPlace,  // score, then add the observation as a new place (openFABMAP's tools)
  LocalizeOnly,    // score only: neither the map nor the robot's state changes
};
Association parseAssociation(const std::string& name);  // "loop-closure" | "new-place" | "localize"
std::string toString(Association mode);

// Every constant of the filter. Defaults are the anchor's (openFABMAP) where it has one.
struct FilterParameters {
  // Prior mass of "a place not in the map" (anchor: 0.9).
  double pNew = 0.9;
  // Of the prior mass on mapped places, the share that follows the motion model from the
  // robot's previous posterior; the rest is spread uniformly so that a loop can close
  // anywhere, whatever the previous belief. Only the previous belief that lands on eligible
  // places counts: prior_j = ((1 - w) / K + w moved_j) / ((1 - w) + w sum moved).
  double motionWeight = 0.5;
  // Motion model: of a place's previous mass, this share moves to its temporal neighbours
  // (half to the place made just before it by the same robot, half to the one made just
  // after), the rest stays (anchor's neighbour bias: 0.5).
  double neighbourBias = 0.5;
  // Data association: a loop closes when the best place's posterior is at least this, in
  // (0, 1]. With a verifier, the gate on the posterior of a revisit (the eligible places'
  // summed posterior) is VerificationOptions::gateThreshold (this one for models written
  // before session 27), and the check decides which of the top candidates it is.
  double loopThreshold = 0.99;
  // Places a robot made or updated in its last `excludeRecent` observations cannot close a
  // loop for it: consecutive images look alike without being a revisit.
  std::uint32_t excludeRecent = 10;
  NewPlaceMethod newPlace = NewPlaceMethod::Sampling;
  // n_s: this many observations of the sampling set, drawn with `samplesSeed` (0 = all).
  std::uint32_t samples = 0;
  std::uint64_t samplesSeed = 1;
  LikelihoodMethod method = LikelihoodMethod::Full;
  BailoutOptions bailout;  // used with LikelihoodMethod::Bailout

  void validate() const;  // throws Error naming the bad parameter
};

enum class Decision { NewPlace, LoopClosure, None };
std::string toString(Decision decision);

// The geometric check of loop-closure candidates, supplied by whoever holds the places'
// features (a PlaceFeatures): called for at most `top` candidates, best posterior first, and
// only when the posterior of a revisit (every eligible place's, summed; with `revisitGate`
// false, the candidates' summed posterior) reaches the loop threshold, with the inliers the
// candidate needs. It must not touch the filter.
//
// Temporal consistency (DBoW2's, Galvez-Lopez & Tardos 2012, Sec. V-C; ORB-SLAM's consistent
// groups): when one of the robot's last `consistentSteps` observations closed a loop with
// place q (the newest such), a candidate at most `consistentSteps` places from q along its
// creator's route continues that loop closure, and needs `consistentMinInliers` instead of
// `minInliers`. A robot that just recognised q is
// expected next to q: that prior is what an isolated check lacks, and what lets the check
// accept the fewer inliers of a revisit seen from further away without accepting them for an
// unrelated look-alike. 0 = no allowance.
struct CandidateVerifier {
  std::uint32_t top = 1;
  std::uint32_t minInliers = 16;
  std::uint32_t consistentMinInliers = 0;
  std::uint32_t consistentSteps = 0;
  // `continued`: the candidate continues the robot's loop closure (it needs
  // consistentMinInliers, raised to the chance bar of
  // VerificationOptions::consistentMaxFalseAlarms, never above a fresh check's).
  std::function<PairVerification(PlaceId, std::uint32_t needed, bool continued)> check;
  // The gate: the posterior of a revisit (true) or the candidates' (false) must reach
  // gateThreshold before any is checked (VerificationOptions::gate).
  bool revisitGate = true;
  // The posterior the gate must reach (VerificationOptions::gateThreshold); 0 = the filter's
  // loop threshold.
  double gateThreshold = 0.0;
  // A candidate among the places of the robot's last `nearPast` observations is checked with
  // `checkByWords` instead (when set): VerificationOptions::nearPast says why.
  std::uint32_t nearPast = 0;
  std::function<PairVerification(PlaceId, std::uint32_t needed, bool continued)> checkByWords{};
  // Check every candidate and close with the passing one of the lowest ln NFA
  // (VerificationOptions::bestOfPassing); else stop at the first that passes. With it the
  // checks of one update may run at the same time on the filter's worker pool, so `check` and
  // `checkByWords` must be safe to call concurrently (candidateVerifier's are: they read the
  // query and the stored features only). A check that throws: the first candidate's exception
  // reaches the caller, as one after another, before the map or the robot changes.
  bool bestOfPassing = false;
};

// A verifier checking `query` against `features` with `options` (its top, inliers and
// consistency settings). Both must outlive it.
CandidateVerifier candidateVerifier(const PlaceFeatures& features, const ObservationFeatures& query,
                                    const VerificationOptions& options);

// One candidate's check, as the decision saw it.
struct VerificationAttempt {
  PlaceId place = 0;
  double posterior = 0.0;
  std::uint32_t needed = 0;  // inliers it needed
  bool consistent = false;   // it continued the robot's previous loop closure (see above)
  PairVerification check;
  bool operator==(const VerificationAttempt&) const = default;
};

struct FilterResult {
  // p(L_i | Z^k) for every place in the map at query time; 0 for excluded places.
  std::vector<double> posterior;
  double newPlacePosterior = 1.0;
  // ln p(Z_k | L_i) per place (-inf where not computed: excluded places with the dense and
  // bail-out methods, discarded ones with the bail-out) and for the new place.
  std::vector<double> logLikelihood;
  double newPlaceLogLikelihood = 0.0;
  SearchStatistics statistics;  // hypotheses, survivors, features evaluated, time
  bool hasBest = false;         // false when no place was eligible
  PlaceId best = 0;             // the eligible place with the highest posterior
  double bestPosterior = 0.0;
  // ln p(best) / (1 - p(best)), computed in log space: it keeps ranking queries where the
  // posterior rounds to 1. With the bail-out each discarded hypothesis counts at the bound on
  // its gap to the leader when it was discarded (below e^-C; SearchStatistics::
  // discardedLogGap), instead of 0.
  double bestLogOdds = -std::numeric_limits<double>::infinity();
  Decision decision = Decision::None;
  PlaceId place = 0;  // the place created or updated by the decision
  // With a verifier: the candidates checked, in order (none when the gate was not reached).
  // `verified` when one passed: `candidate` is that place, and its check is the last (with
  // bestOfPassing, the chosen one of several passing is moved last). Otherwise `candidate` is
  // the best.
  std::vector<VerificationAttempt> verification;
  bool verified = false;
  PlaceId candidate = 0;
};

// A robot's filter state between observations: what a restarted map server needs to answer
// the robot's next query exactly as if it had never stopped.
struct RobotSnapshot {
  // The robot's posterior after its last observation, sparse: ascending place ids, masses in
  // (0, 1]. The filter keeps at most kBeliefEntries of the largest masses, none below
  // kBeliefFloor; the mass left out joins the uniform share of the next prior (as the mass
  // on excluded places does), so a diffuse belief costs neither memory nor storage.
  std::vector<std::pair<PlaceId, double>> belief;
  std::vector<PlaceId> recent;  // places made or updated by its last observations, oldest first
  bool hasCreated = false;
  PlaceId lastCreated = 0;  // the last place this robot made
  // The places of its last observations (at most kNearPastKept), oldest first: its near past
  // (VerificationOptions::nearPast). Empty in databases written before session 26.
  std::vector<PlaceId> nearPast;
  bool operator==(const RobotSnapshot&) const = default;
};
inline constexpr std::size_t kBeliefEntries = 1024;
inline constexpr double kBeliefFloor = 1e-12;

// The state of a robot that localizes in a map without changing it, kept by the caller: with
// it, LocalizeOnly queries form a recursive filter as FAB-MAP's mapping does (the previous
// posterior, moved by the motion model, is the next prior) and verified matches give the
// temporal consistency of CandidateVerifier. Without it each query is scored on its own.
// Valid for the filter it was used with, also while other robots grow its map (place ids
// are stable, and the mass on "not in the map" is not kept); reset() when the robot is
// known to be somewhere else.
class LocalizationTrack {
 public:
  void reset() {
    belief_.clear();
    matched_.clear();
  }

 private:
  friend class LocationFilter;
  std::vector<std::pair<PlaceId, double>> belief_;  // as RobotSnapshot::belief
  std::deque<std::optional<PlaceId>> matched_;      // verified place per query, newest last
};

class LocationFilter {
 public:
  // `model` must outlive the filter. Sampling-set observations must be valid for it.
  LocationFilter(const ObservationModel& model, const std::vector<Observation>& samplingSet,
                 FilterParameters parameters);

  // Scores `z` for `robot`, then applies `mode`. Without a verifier a loop closes on the best
  // place when its posterior reaches the loop threshold (FAB-MAP). With one, the top
  // candidates are checked when the posterior of a revisit reaches it, and a loop closes only
  // on the first that passes the geometric check; when none passes the observation is a new
  // place.
  // An observation of no words never closes a loop (it is a new place, its PDF is still
  // given): a blank wall or a covered lens is evidence of absence only, which the posterior
  // can make confident (RTAB-Map ignores such "bad signatures" for loop closure too).
  // `track` (LocalizeOnly only, else ignored) carries the robot's state from query to query.
  // Not re-entrant: the verifier's check must not call process on this filter (the update
  // reuses its scratch buffers after the check).
  FilterResult process(const std::string& robot, const Observation& z, Association mode,
                       const CandidateVerifier* verifier = nullptr,
                       LocalizationTrack* track = nullptr);

  // Adds `z` as a new place made by `robot` without scoring it (bulk loading, benchmarks).
  PlaceId addPlace(const std::string& robot, const Observation& z);
  // Appends a place with its whole model, made by `creator` (reloading a stored map: call in
  // place-id order, then restoreRobot for each robot). Throws Error on an invalid model.
  PlaceId restorePlace(const std::string& creator, PlaceModel place);
  // The same for consecutive places at once (PlaceIndex::add of a span: much faster for a
  // large map); creators[k] made places[k]. Nothing changes when a model is invalid.
  PlaceId restorePlaces(std::span<const std::string> creators, std::span<const PlaceModel> places);
  // Replaces a robot's state; throws Error when it names places the map does not have.
  void restoreRobot(const std::string& robot, const RobotSnapshot& snapshot);
  // The state of a robot that changed the map; nullopt for one that never did.
  std::optional<RobotSnapshot> robot(const std::string& robot) const;
  std::vector<std::string> robotNames() const { return robotNames_; }

  // A stored query's FilterResult::statistics.costModel, replayed in the order the queries
  // were made, so that a reopened map's bail-out decides when to race as the map that never
  // closed would (RaceCostModel). False when it now decides otherwise (other settings).
  bool replayRaceCost(const RaceCostEntry& entry) { return bailout_.replayCostModel(entry); }
  void setRaceCostQuiet(bool quiet) { bailout_.setCostModelQuiet(quiet); }
  // For a replay that processes stored queries again (fabmap db check --replay): whether the
  // next one consults the model, as its record says it did.
  void useRaceCost(bool used) { bailout_.setCostModelUsed(used); }

  // Switches how likelihoods are computed; the map and the robots' states stay.
  void setLikelihoodMethod(LikelihoodMethod method) { parameters_.method = method; }
  // Threads for the likelihood pass (the full method; the bail-out's postings walks, or its
  // exact pass where it does not race) and for an update's geometric checks when every
  // candidate is checked (CandidateVerifier::bestOfPassing: the checks must then be safe to
  // call concurrently); nullptr = the caller's thread only. The pool must outlive the
  // filter's use of it. Results do not depend on it.
  void setWorkerPool(WorkerPool* pool) {
    pool_ = pool;
    bailout_.setWorkerPool(pool);
  }

  const PlaceIndex& places() const { return places_; }
  const FilterParameters& parameters() const { return parameters_; }
  const std::string& creatorOf(PlaceId id) const { return robotNames_[meta_[id].creator]; }

  // ln p(Z | L_new) alone, by the exact sparse calculation.
  double newPlaceLogLikelihood(const std::vector<ActiveWord>& active) const;

 private:
  WorkerPool* pool_ = nullptr;
  struct PlaceMeta {
    std::uint32_t creator;
    PlaceId previous;  // made just before by the same robot, or self
    PlaceId next;      // made just after by the same robot, or self
  };
  struct RobotState {
    std::uint32_t index = 0;
    std::vector<std::pair<PlaceId, double>> belief;  // see RobotSnapshot::belief
    std::deque<PlaceId> recent;    // places made or updated by its last observations
    std::deque<PlaceId> nearPast;  // the same for its last kNearPastKept observations
    bool hasCreated = false;
    PlaceId lastCreated = 0;  // the last place this robot made
  };

  RobotState& robotState(const std::string& robot);
  PlaceId appendPlace(RobotState& state, PlaceModel place);
  void linkPlace(RobotState& state, PlaceId id);  // its route: after the creator's last place
  // Keeps the largest masses of a posterior over k places (+ the new place's at index k).
  // `support`: when not null, the only places whose posterior may be non-zero, ascending.
  static void keepBelief(std::vector<std::pair<PlaceId, double>>& belief,
                         const std::vector<double>& posterior, double newPlace,
                         const std::vector<PlaceId>* support);
  // The place the robot closed a loop with (or, tracked, was verified at) most recently within
  // its last `steps` observations.
  std::optional<PlaceId> recentClosure(const RobotState& state, const LocalizationTrack* track,
                                       std::uint32_t steps) const;
  // Checks the top candidates of r (see process) and fills r.verification/verified/candidate;
  // `closedWith` is recentClosure's answer.
  // `support` as keepBelief's.
  // `state`: the robot's, for its near past (null: none).
  void verify(const CandidateVerifier& verifier, std::optional<PlaceId> closedWith,
              const RobotState* state, const std::vector<PlaceId>* support, FilterResult& r) const;
  // Whether place `j` is at most `steps` places from `q` along q's creator's route.
  bool near(PlaceId q, PlaceId j, std::uint32_t steps) const;
  // Fills mapLogPrior_ with ln((1 - p_new) prior), the prior over places summing to 1 over
  // the eligible ones (eligible_, `eligibleCount` of them; `excluded` the others), -inf where
  // it is 0; returns how many are finite.
  std::size_t motionPrior(const std::vector<std::pair<PlaceId, double>>& belief,
                          const std::deque<PlaceId>& excluded, std::size_t eligibleCount);
  // Fills r.logLikelihood, r.newPlaceLogLikelihood and r.statistics.
  // `stored`: the query changes the map, so a place database keeps it (and the bail-out's
  // RaceCostModel may learn from it).
  // `mapHypotheses`: the finite entries of mapLogPrior. Returns true when `support` then holds
  // the only places with a finite likelihood, ascending (after a race that left few).
  bool score(const Observation& z, const std::vector<double>& mapLogPrior,
             std::size_t mapHypotheses, FilterResult& r, bool stored,
             std::vector<PlaceId>& support) const;
  const PlaceIndex& newPlaceIndex() const {
    return parameters_.newPlace == NewPlaceMethod::Sampling ? samples_ : meanField_;
  }

  const ObservationModel& model_;
  FilterParameters parameters_;
  PlaceIndex places_;
  PlaceIndex samples_;
  PlaceIndex meanField_;  // holds one place with no observations
  BailoutSearch bailout_;
  DenseScorer dense_;
  // Per-query scratch, reused so that large maps do not page-fault on every query.
  std::vector<std::uint8_t> eligible_;
  std::vector<double> moved_, mapLogPrior_, logPosterior_;  // moved_: zero between queries
  std::vector<PlaceId> touched_, support_;
  std::vector<PlaceMeta> meta_;
  std::vector<std::string> robotNames_;
  std::unordered_map<std::string, RobotState> robots_;
};

}  // namespace fabmap
