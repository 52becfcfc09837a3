// fabmap run / fabmap eval: a sequence through the filter, and its score against ground truth.

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <numeric>
#include <optional>

#include "commands.hpp"
#include "fabmap/evaluation.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/progress.hpp"
#include "json.hpp"
#include "parameters.hpp"
#include "sequence.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

// What a check that passed by a tight fit (fewer inliers than its bar asks at the RANSAC
// threshold) says of it, else nothing.
std::string tightFit(const PairVerification& check, const VerificationOptions& options) {
  return check.passed && check.fitPixels < options.ransacThreshold
             ? fmt::format(", passed by a tight fit within {:.2f} px", check.fitPixels)
             : std::string();
}

struct RunOptions {
  std::string model, images, words, features, out, decisions, mode = "loop-closure",
                                                              robot = "robot";
  std::size_t top = 0;
  // Two traversals: the first N images build the map (in --mode), the others only localize
  // (as another robot, so nothing of the first traversal is excluded as recent).
  std::size_t referenceCount = 0;
  bool independentQueries = false;           // two traversals: no belief carried between queries
  PrRanking ranking;                         // of the PR curve
  std::string rankBy = "log-odds+geometry";  // eval --rank-by: log-odds+geometry | log-odds
  std::size_t tolerance = 0;  // eval: a match within this many frames of a true one counts
  // A lower frame rate: images strideOffset, strideOffset + stride, ... only (the ground
  // truth with them).
  std::size_t stride = 1, strideOffset = 0;
  // Persistence: the map lives in this database; observation k of the sequence is the
  // robot's sequence number k, so a second run over the same sequence resumes it.
  std::string db, durability = "synced";
  std::size_t start = 0;
  unsigned threads = 0;  // of the likelihood pass and the checks; 0 = every core
  std::optional<std::size_t> stop;
  std::vector<std::string> extensions;
  // eval only
  std::string groundTruth, report, plot, label, compare;
  ParameterOptions parameters;
};

struct QueryRecord {
  FilterResult result;
  double updateMs;
  bool verifiable = false;  // the observation had features and verification was on
};

struct SequenceRun {
  Model model;
  ModelParameters parameters;
  ImageSequence sequence;
  std::vector<QueryRecord> queries;
  std::vector<std::vector<std::size_t>> placeImages;  // images folded into each place
  std::vector<double> updateMs;
  std::vector<double> checkMs;         // each geometric check (in-memory runs)
  std::shared_ptr<WorkerPool> pool;    // likelihood pass and checks (before map: outlives it)
  std::shared_ptr<PersistentMap> map;  // with --db
  std::size_t first = 0;               // sequence index of queries[0] (--start)
  std::size_t imagesBeforeStride = 0;  // the sequence's length before --stride
};

SequenceRun loadSequence(const RunOptions& o) {
  if (o.stride > 1 && !o.db.empty())
    throw Error(
        "--stride does not go with --db: a database numbers a robot's observations by image, and "
        "a strided run would give other images the same numbers");
  SequenceRun run;
  std::unique_ptr<PlaceStore> store;
  if (!o.db.empty()) {
    StoreOptions options;
    options.durability = parseDurability(o.durability);
    std::optional<Model> given;
    if (!o.model.empty()) given = loadModel(o.model);
    store = openOrCreateStore(o.db, given, options);
    run.model = store->model();
  } else {
    if (o.model.empty()) throw Error("give the model as --model FILE (or a database as --db)");
    run.model = loadModel(o.model);
  }
  run.parameters = o.parameters.applyTo(run.model.parameters);
  if (store) run.map = std::make_shared<PersistentMap>(std::move(store), run.parameters);
  if (!o.features.empty() && o.words.empty())
    throw Error("--features goes with --words (images give their features themselves)");
  run.sequence = o.images.empty() ? readWordSequence(run.model, o.words, o.features)
                                  : quantizeImages(run.model, o.images, o.extensions,
                                                   {std::filesystem::path(o.groundTruth)});
  run.imagesBeforeStride = run.sequence.observations.size();
  run.sequence = everyNth(std::move(run.sequence), o.stride, o.strideOffset);
  return run;
}

// A stored answer as a filter result: the top places only (what a repeat request gets).
FilterResult storedResult(const StoredResult& s) {
  FilterResult r;
  r.decision = s.decision;
  r.place = s.place;
  r.hasBest = s.hasBest;
  r.best = s.best;
  r.bestPosterior = s.bestPosterior;
  r.bestLogOdds = s.bestLogOdds;
  r.newPlacePosterior = s.newPlacePosterior;
  for (const auto& [place, p] : s.top) {
    if (place >= r.posterior.size()) r.posterior.resize(place + 1, 0.0);
    r.posterior[place] = p;
  }
  r.statistics.hypotheses = s.hypotheses;
  r.statistics.survivors = s.survivors;
  r.statistics.meanFeatures = s.meanFeatures;
  r.statistics.raced = s.raced;
  r.statistics.milliseconds = s.milliseconds;
  r.verification = s.verification;
  r.verified = s.verified;
  r.candidate = s.verified ? s.place : s.best;
  return r;
}

// Runs run.sequence through a new filter, or through run.map (then observations before
// --start are skipped, those already stored give their stored answers); fills the queries
// and places of `run`.
void runFilter(const RunOptions& o, SequenceRun& run) {
  run.queries.clear();
  run.placeImages.clear();
  run.updateMs.clear();
  run.checkMs.clear();
  const Association buildMode = parseAssociation(o.mode);
  const VerificationOptions& verification = run.parameters.verification;
  PlaceFeatures placeFeatures;  // in-memory runs; a PersistentMap keeps its own
  const ObservationModel observationModel(run.model.tree, run.parameters.detector,
                                          run.parameters.placePrior);
  std::optional<LocationFilter> filter;
  if (!run.pool) run.pool = std::make_shared<WorkerPool>(o.threads);
  if (run.map) {
    run.map->setWorkerPool(run.pool.get());
    // Images of this robot already in the map: its sequence numbers are image indexes.
    const auto& map = *run.map;
    run.placeImages.resize(map.filter().places().size());
    map.store().forEachObservation([&](const StoredObservation& s) {
      if (s.robot == o.robot && s.result.place < run.placeImages.size())
        run.placeImages[s.result.place].push_back(s.sequence);
    });
  } else {
    filter.emplace(observationModel, run.model.samplingSet, run.parameters.filter);
    filter->setWorkerPool(run.pool.get());
  }
  const std::size_t n = run.sequence.observations.size();
  const std::size_t stop = std::min(n, o.stop.value_or(n));
  if (o.start > stop) throw Error(fmt::format("--start {} is after --stop {}", o.start, stop));
  if (o.referenceCount >= n && o.referenceCount > 0)
    throw Error(fmt::format("--reference-count {} leaves no query among the {} observations",
                            o.referenceCount, n));
  spdlog::info("running observations {}..{} of {}, mode {}{}, new place by {}, verification {}{}",
               o.start, stop, n, toString(buildMode),
               o.referenceCount
                   ? fmt::format(" for the first {}, then localize only", o.referenceCount)
                   : "",
               toString(run.parameters.filter.newPlace), toString(verification.model),
               run.map ? fmt::format(", map in '{}'", o.db) : "");
  const std::string queryRobot = o.robot + "-query";
  // The query traversal is one robot localizing in the reference map: its belief and its
  // verified matches carry from query to query (LocalizationTrack), unless asked otherwise.
  LocalizationTrack queryTrack;
  run.first = o.start;
  ProgressBar bar("filter", stop - o.start);
  std::mutex checkMsMutex;  // the checks of one update run on the pool's threads
  for (std::size_t k = o.start; k < stop; ++k) {
    const auto start = std::chrono::steady_clock::now();
    FilterResult r;
    bool repeated = false;
    const bool reference = o.referenceCount == 0 || k < o.referenceCount;
    const Association mode = reference ? buildMode : Association::LocalizeOnly;
    const std::string& robot = reference ? o.robot : queryRobot;
    const ObservationFeatures& features = run.sequence.features[k];
    const bool verifiable = verification.enabled() && !features.empty();
    LocalizationTrack* track = reference || o.independentQueries ? nullptr : &queryTrack;
    if (run.map) {
      MapAnswer a =
          run.map->process(robot, k, run.sequence.observations[k], mode, features, 0, track);
      repeated = a.repeated;
      r = repeated ? storedResult(a.observation.result) : std::move(*a.result);
    } else {
      CandidateVerifier verifier = candidateVerifier(placeFeatures, features, verification);
      auto timed = [&run, &checkMsMutex](auto check) {
        return [&run, &checkMsMutex, check = std::move(check)](PlaceId place, std::uint32_t needed,
                                                               bool continued) {
          const auto t0 = std::chrono::steady_clock::now();
          PairVerification v = check(place, needed, continued);
          const double ms =
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                  .count();
          const std::lock_guard lock(checkMsMutex);
          run.checkMs.push_back(ms);
          return v;
        };
      };
      verifier.check = timed(std::move(verifier.check));
      verifier.checkByWords = timed(std::move(verifier.checkByWords));
      r = filter->process(robot, run.sequence.observations[k], mode,
                          verifiable ? &verifier : nullptr, track);
      if (r.decision != Decision::None) placeFeatures.add(r.place, features);
    }
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (!r.verification.empty() && spdlog::should_log(spdlog::level::debug)) {
      std::string checks;
      for (const VerificationAttempt& a : r.verification)
        checks += fmt::format(" place {} (p = {:.4f}): {} of {} correspondences, {} needed{}{};",
                              a.place, a.posterior, a.check.inliers, a.check.correspondences,
                              a.needed, tightFit(a.check, verification),
                              a.consistent ? " (continues the previous loop closure)" : "");
      spdlog::debug("{}: checked{}", run.sequence.names[k], checks);
    }
    if (r.decision != Decision::None) {
      if (r.place >= run.placeImages.size()) run.placeImages.resize(r.place + 1);
      auto& images = run.placeImages[r.place];
      if (!repeated) images.push_back(k);
      if (r.decision == Decision::LoopClosure && !repeated) {
        spdlog::info(
            "{}: loop closure with place {} (image {}), p = {:.4f}{}", run.sequence.names[k],
            r.place, images.front() < n ? run.sequence.names[images.front()] : "?",
            r.posterior[r.place],
            r.verified
                ? fmt::format(", verified with {} inliers{}{}", r.verification.back().check.inliers,
                              tightFit(r.verification.back().check, verification),
                              r.verification.back().consistent
                                  ? fmt::format(" ({} needed: it continues the previous loop "
                                                "closure)",
                                                r.verification.back().needed)
                                  : "")
                : "");
      }
    }
    run.updateMs.push_back(ms);
    run.queries.push_back({std::move(r), ms, verifiable});
    bar.update(k + 1 - o.start);
  }
  bar.finish();
  if (run.map && run.map->store().options().durability == Durability::Batched)
    run.map->store().sync();
}

SequenceRun runSequence(const RunOptions& o) {
  SequenceRun run = loadSequence(o);
  runFilter(o, run);
  return run;
}

void writePdf(const SequenceRun& run, const std::string& path, std::size_t top) {
  auto out = fmt::output_file(path);
  out.print("query,hypothesis,posterior\n");
  for (std::size_t k = 0; k < run.queries.size(); ++k) {
    const FilterResult& r = run.queries[k].result;
    std::vector<PlaceId> ids;
    for (PlaceId i = 0; i < r.posterior.size(); ++i)
      if (r.posterior[i] > 0.0) ids.push_back(i);
    if (top > 0 && ids.size() > top) {
      std::partial_sort(ids.begin(), ids.begin() + static_cast<std::ptrdiff_t>(top), ids.end(),
                        [&](PlaceId a, PlaceId b) { return r.posterior[a] > r.posterior[b]; });
      ids.resize(top);
      std::sort(ids.begin(), ids.end());
    }
    // Shortest exact form: PDFs of two runs compare equal only when they are bit for bit.
    for (PlaceId i : ids) out.print("{},{},{}\n", k + run.first, i, r.posterior[i]);
    out.print("{},new,{}\n", k + run.first, r.newPlacePosterior);
  }
}

void writeDecisions(const SequenceRun& run, const std::string& path) {
  auto out = fmt::output_file(path);
  out.print(
      "query,image,decision,place,best_place,best_posterior,new_place_posterior,update_ms,"
      "verified,inliers\n");
  for (std::size_t k = 0; k < run.queries.size(); ++k) {
    const FilterResult& r = run.queries[k].result;
    std::uint32_t inliers = 0;
    for (const auto& a : r.verification)
      if (a.check.passed || (!r.verified && a.check.inliers > inliers)) inliers = a.check.inliers;
    out.print("{},{},{},{},{},{:.9g},{:.9g},{:.4f},{},{}\n", k + run.first,
              run.sequence.names[k + run.first], toString(r.decision), r.place,
              r.hasBest ? std::to_string(r.best) : "", r.hasBest ? r.bestPosterior : 0.0,
              r.newPlacePosterior, run.queries[k].updateMs, r.verified ? 1 : 0, inliers);
  }
}

struct Score {
  std::vector<QueryOutcome> outcomes;
  PrEvaluation pr;
  double meanMs = 0;
  std::size_t loops = 0, falseLoops = 0, verifiedLoops = 0;
  double recallAt1 = 0, recallAt5 = 0;  // among the queries with a true match
};

// Which earlier images a query is scored against: all before it, or the reference traversal.
struct Matcher {
  const GroundTruth& gt;
  std::size_t referenceCount, tolerance;

  // Images a query may be matched to: those before it (and of the reference traversal).
  std::size_t limit(std::size_t k) const {
    return referenceCount ? std::min(k, referenceCount) : k;
  }
  bool isQuery(std::size_t k) const { return k >= referenceCount; }
  bool hasTrueMatch(std::size_t k) const {
    for (std::size_t j = 0; j < limit(k); ++j)
      if (gt.same(k, j)) return true;
    return false;
  }
  // Image j (of the candidate place) shows query k's place, within the tolerance.
  bool matches(std::size_t k, std::size_t j) const {
    if (j >= limit(k)) return false;
    const std::size_t lo = j > tolerance ? j - tolerance : 0;
    const std::size_t hi = std::min(limit(k), j + std::min(tolerance, limit(k)) + 1);
    for (std::size_t i = lo; i < hi; ++i)
      if (gt.same(k, i)) return true;
    return false;
  }
  bool placeMatches(const SequenceRun& run, std::size_t k, PlaceId place) const {
    if (place >= run.placeImages.size()) return false;
    const auto& images = run.placeImages[place];
    return std::any_of(images.begin(), images.end(),
                       [&](std::size_t j) { return j < k && matches(k, j); });
  }
};

Score scoreRun(const SequenceRun& run, const GroundTruth& gt, const RunOptions& o) {
  const std::size_t n = run.queries.size();
  const Matcher m{gt, o.referenceCount, o.tolerance};
  std::vector<QueryOutcome> outcomes;
  Score score;
  std::size_t withMatch = 0, at1 = 0, at5 = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const FilterResult& r = run.queries[k].result;
    if (r.decision == Decision::LoopClosure) {
      ++score.loops;
      score.verifiedLoops += r.verified;
      // The place's images before this query (the query itself was just folded in).
      score.falseLoops += !m.placeMatches(run, k, r.place);
    }
    if (!m.isQuery(k)) continue;
    QueryOutcome q;
    q.hasTrueMatch = m.hasTrueMatch(k);
    q.hasCandidate = r.hasBest;
    q.verified = r.verified;
    if (r.verified && !r.verification.empty()) {
      q.inliers = r.verification.back().check.inliers;
      q.chanceInliers = r.verification.back().check.chanceInliers;
    }
    const PlaceId candidate = r.verified ? r.candidate : r.best;
    q.posterior = r.hasBest && candidate < r.posterior.size() ? r.posterior[candidate] : 0.0;
    q.score = r.bestLogOdds;
    // Ranked with the geometry, a verified candidate other than the best place ranks by its
    // own log-odds (below 0 as a rule, since the best place holds more of the posterior), the
    // odds its own check's evidence adds to. By log-odds alone, as before: the best place's.
    if (o.ranking.geometry && r.verified && r.candidate != r.best && q.posterior > 0.0)
      q.score = std::log(q.posterior) - std::log1p(-q.posterior);
    // The evidence of the candidate's own check (the passing one, else the best place's):
    // another candidate's geometry says nothing of it.
    if (r.verified && !r.verification.empty()) {
      q.geometry = std::max(0.0, -r.verification.back().check.logFalseAlarms);
    } else if (r.hasBest) {
      for (const auto& a : r.verification)
        if (a.place == r.best) q.geometry = std::max(0.0, -a.check.logFalseAlarms);
    }
    if (r.hasBest) q.correct = m.placeMatches(run, k, candidate);
    if (q.hasTrueMatch) {
      ++withMatch;
      at1 += q.correct;
      // The five most likely places (the verified one counts among them).
      std::vector<PlaceId> top;
      for (PlaceId j = 0; j < r.posterior.size(); ++j)
        if (r.posterior[j] > 0.0) top.push_back(j);
      const std::size_t keep = std::min<std::size_t>(5, top.size());
      std::partial_sort(top.begin(), top.begin() + static_cast<std::ptrdiff_t>(keep), top.end(),
                        [&](PlaceId a, PlaceId b) { return r.posterior[a] > r.posterior[b]; });
      top.resize(keep);
      at5 += q.correct || std::any_of(top.begin(), top.end(),
                                      [&](PlaceId j) { return m.placeMatches(run, k, j); });
    }
    outcomes.push_back(q);
  }
  score.pr = evaluatePrecisionRecall(outcomes, o.ranking);
  score.outcomes = std::move(outcomes);
  score.meanMs =
      std::accumulate(run.updateMs.begin(), run.updateMs.end(), 0.0) / std::max<std::size_t>(1, n);
  if (withMatch > 0) {
    score.recallAt1 = static_cast<double>(at1) / static_cast<double>(withMatch);
    score.recallAt5 = static_cast<double>(at5) / static_cast<double>(withMatch);
  }
  return score;
}

std::string percent(double x) {
  return fmt::format("{:.1f}%", 100 * x);
}

void evaluate(const RunOptions& o, SequenceRun& run) {
  const std::size_t n = run.queries.size();
  const GroundTruth gt =
      loadGroundTruth(o.groundTruth, run.imagesBeforeStride).every(o.stride, o.strideOffset);
  const Score score = scoreRun(run, gt, o);
  const PrEvaluation& e = score.pr;
  const double meanMs = score.meanMs;
  const VerificationOptions& verification = run.parameters.verification;
  std::size_t verifiable = 0;
  for (const auto& q : run.queries) verifiable += q.verifiable;
  const std::string withGeometry =
      o.ranking.geometry ? " plus its check's geometric evidence (-ln NFA)" : "";
  const std::string ranking =
      verifiable == 0 ? "the best place's log-odds"
      : o.ranking.strongInliers > 0
          ? fmt::format(
                "verified loop closures with at least {} inliers, then the other verified "
                "ones, then unverified candidates; by the best place's log-odds within each{}",
                o.ranking.strongInliers, withGeometry)
          : fmt::format("verified loop closures first, then the best place's log-odds{}",
                        withGeometry);
  spdlog::info(
      "{} queries, {} with a true match (tolerance {} frames{}): recall at 100% precision {} "
      "(at 99%: {}), recall@1 {}, recall@5 {}, average precision {:.3f}; {} loop closures, {} "
      "false, {} verified; mean update {:.3f} ms, {} places",
      e.queries, e.queriesWithTrueMatch, o.tolerance,
      o.referenceCount ? fmt::format(", against the first {} images", o.referenceCount) : "",
      percent(e.recallAt100Precision), percent(e.recallAt99Precision), percent(score.recallAt1),
      percent(score.recallAt5), e.averagePrecision, score.loops, score.falseLoops,
      score.verifiedLoops, meanMs, run.placeImages.size());

  // The same sequence through another method, for a side-by-side comparison.
  std::optional<Score> other;
  std::string otherName;
  if (!o.compare.empty()) {
    SequenceRun second = run;
    second.parameters.filter.method = parseLikelihoodMethod(o.compare);
    otherName = o.compare;
    runFilter(o, second);
    other = scoreRun(second, gt, o);
    spdlog::info(
        "{}: recall at 100% precision {}, recall@1 {}, {} loop closures ({} false), mean update "
        "{:.3f} ms, {} places",
        o.compare, percent(other->pr.recallAt100Precision), percent(other->recallAt1), other->loops,
        other->falseLoops, other->meanMs, second.placeImages.size());
  }

  if (!o.report.empty()) {
    // Verified loop closures that needed only consistent_min_inliers.
    std::size_t continued = 0;
    for (const auto& q : run.queries)
      continued += q.result.decision == Decision::LoopClosure && q.result.verified &&
                   !q.result.verification.empty() && q.result.verification.back().consistent;
    auto out = fmt::output_file(o.report);
    out.print("{{\n");
    out.print("  \"queries\": {},\n", e.queries);
    out.print("  \"queries_with_true_match\": {},\n", e.queriesWithTrueMatch);
    out.print("  \"recall_at_100_precision\": {:.6f},\n", e.recallAt100Precision);
    out.print("  \"recall_at_99_precision\": {:.6f},\n", e.recallAt99Precision);
    out.print("  \"recall_at_1\": {:.6f},\n", score.recallAt1);
    out.print("  \"recall_at_5\": {:.6f},\n", score.recallAt5);
    out.print("  \"average_precision\": {:.6f},\n", e.averagePrecision);
    out.print("  \"ranking\": {},\n", jsonString(ranking));
    // Thresholds are on the candidate's log-odds (ln p / (1 - p)), within the tier, plus its
    // check's geometry when ranked by it (--rank-by).
    out.print("  \"log_odds_threshold_at_100_precision\": {},\n",
              jsonNumber(e.thresholdAt100Precision));
    out.print("  \"threshold_at_100_precision_verified\": {},\n",
              e.verifiedAt100Precision ? "true" : "false");
    out.print("  \"threshold_at_100_precision_strong\": {},\n",
              e.strongAt100Precision ? "true" : "false");
    out.print("  \"tolerance\": {},\n", o.tolerance);
    out.print("  \"reference_count\": {},\n", o.referenceCount);
    out.print("  \"stride\": {},\n  \"stride_offset\": {},\n", o.stride, o.strideOffset);
    if (o.referenceCount > 0)
      out.print("  \"queries_tracked\": {},\n", o.independentQueries ? "false" : "true");
    out.print("  \"loop_closures\": {},\n", score.loops);
    out.print("  \"false_loop_closures\": {},\n", score.falseLoops);
    out.print("  \"verified_loop_closures\": {},\n", score.verifiedLoops);
    out.print(
        "  \"verification\": {{\"model\": {}, \"min_inliers\": {}, \"top\": {}, \"gate\": {}, "
        "\"gate_threshold\": {}, "
        "\"ransac_threshold\": {}, \"consistent_min_inliers\": {}, \"consistent_steps\": {}, "
        "\"max_false_alarms\": {}, \"consistent_max_false_alarms\": {}, \"second_words\": {}, "
        "\"tight_fit_factor\": {}, \"signature_ratio\": {}, \"near_past\": {}, "
        "\"best_of_passing\": {}, \"mutual_signatures\": {}, \"loop_closures_continued\": {}, "
        "\"verifiable_observations\": {}, \"checks\": {}, "
        "\"median_check_ms\": {:.4f}, \"p99_check_ms\": {:.4f}}},\n",
        jsonString(toString(verification.model)), verification.minInliers, verification.top,
        jsonString(toString(verification.gate)), verification.gateThreshold,
        verification.ransacThreshold, verification.consistentMinInliers,
        verification.consistentSteps, verification.maxFalseAlarms,
        verification.consistentMaxFalseAlarms, verification.secondWords ? "true" : "false",
        verification.tightFitFactor, verification.signatureRatio, verification.nearPast,
        verification.bestOfPassing ? "true" : "false",
        verification.mutualSignatures ? "true" : "false", continued, verifiable, run.checkMs.size(),
        run.checkMs.empty() ? 0.0 : median(run.checkMs),
        run.checkMs.empty() ? 0.0 : quantile(run.checkMs, 0.99));
    out.print("  \"mean_update_ms\": {:.6f},\n", meanMs);
    out.print("  \"median_update_ms\": {:.6f},\n", median(run.updateMs));
    out.print("  \"mean_quantize_ms\": {:.6f},\n", run.sequence.meanQuantizeMs);
    out.print("  \"method\": {},\n", jsonString(toString(run.parameters.filter.method)));
    if (run.parameters.filter.method == LikelihoodMethod::Bailout) {
      const auto& b = run.parameters.filter.bailout;
      out.print(
          "  \"bailout\": {{\"epsilon\": {}, \"margin\": {}, \"bound\": {}, \"order\": {}}},\n",
          b.epsilon, b.margin, jsonString(toString(b.policy)), jsonString(toString(b.order)));
    }
    double hyp = 0, surv = 0, feat = 0, act = 0, raced = 0, words = 0;
    for (const auto& q : run.queries) {
      raced += q.result.statistics.raced;
      hyp += q.result.statistics.hypotheses;
      surv += q.result.statistics.survivors;
      feat += q.result.statistics.meanFeatures;
      act += q.result.statistics.activeWords;
    }
    for (const auto& z : run.sequence.observations) words += static_cast<double>(z.size());
    double features = 0;
    std::size_t maxFeatures = 0;
    for (const auto& f : run.sequence.features) {
      features += static_cast<double>(f.features.size());
      maxFeatures = std::max(maxFeatures, f.features.size());
    }
    const double nq = std::max<double>(1.0, static_cast<double>(n));
    out.print(
        "  \"search\": {{\"mean_hypotheses\": {:.3f}, \"mean_survivors\": {:.3f}, "
        "\"mean_features_per_hypothesis\": {:.3f}, \"mean_active_words\": {:.3f}, "
        "\"raced_fraction\": {:.3f}}},\n",
        hyp / nq, surv / nq, feat / nq, act / nq, raced / nq);
    out.print("  \"mean_words_per_image\": {:.3f},\n", words / nq);
    out.print("  \"features_per_image\": {{\"mean\": {:.3f}, \"max\": {}}},\n", features / nq,
              maxFeatures);
    out.print("  \"mean_share_of_vocabulary\": {:.6f},\n",
              words / nq / static_cast<double>(run.model.vocabularySize()));
    out.print("  \"mode\": {},\n", jsonString(o.mode));
    out.print("  \"new_place\": {},\n", jsonString(toString(run.parameters.filter.newPlace)));
    out.print("  \"places\": {},\n", run.placeImages.size());
    out.print("  \"vocabulary_size\": {},\n", run.model.vocabularySize());
    out.print("  \"model\": {},\n", jsonString(run.model.description));
    out.print("  \"ground_truth\": {},\n", jsonString(o.groundTruth));
    if (other) {
      out.print(
          "  \"comparison\": {{\"method\": {}, \"recall_at_100_precision\": {:.6f}, "
          "\"recall_at_1\": {:.6f}, \"mean_update_ms\": {:.6f}, \"loop_closures\": {}, "
          "\"false_loop_closures\": {}}},\n",
          jsonString(otherName), other->pr.recallAt100Precision, other->recallAt1, other->meanMs,
          other->loops, other->falseLoops);
    }
    out.print("  \"pr_curve\": [");
    for (std::size_t i = 0; i < e.curve.size(); ++i) {
      out.print(
          "{}\n    {{\"verified\": {}, \"strong\": {}, \"log_odds\": {}, "
          "\"precision\": {:.6f}, \"recall\": {:.6f}}}",
          i ? "," : "", e.curve[i].verified ? "true" : "false",
          e.curve[i].strong ? "true" : "false", jsonNumber(e.curve[i].threshold),
          e.curve[i].precision, e.curve[i].recall);
    }
    out.print("\n  ],\n  \"best_matches\": [");
    const std::size_t first = o.referenceCount;
    for (std::size_t k = first; k < n; ++k) {
      const FilterResult& r = run.queries[k].result;
      const QueryOutcome& q = score.outcomes[k - first];
      const PlaceId candidate = r.verified ? r.candidate : r.best;
      // The passing check when verified (what the ranking used), else the best one tried.
      std::uint32_t inliers = 0, correspondences = 0;
      for (const auto& a : r.verification) {
        if (a.check.inliers >= inliers) correspondences = a.check.correspondences;
        inliers = std::max(inliers, a.check.inliers);
      }
      if (r.verified) {
        inliers = r.verification.back().check.inliers;
        correspondences = r.verification.back().check.correspondences;
      }
      out.print(
          "{}\n    {{\"query\": {}, \"image\": {}, \"best_place\": {}, \"posterior\": {:.6g}, "
          "\"verified\": {}, \"checked\": {}, \"inliers\": {}, \"correspondences\": {}, "
          "\"needed\": {}, \"fit_pixels\": {:.3g}, \"log_odds\": {}, \"geometry\": {:.6g}, "
          "\"correct\": {}, "
          "\"has_true_match\": {}, \"decision\": \"{}\"}}",
          k > first ? "," : "", k, jsonString(run.sequence.names[k]),
          r.hasBest ? std::to_string(candidate) : "null", q.posterior,
          r.verified ? "true" : "false", r.verification.size(), inliers, correspondences,
          r.verified ? r.verification.back().needed : 0,
          r.verified ? r.verification.back().check.fitPixels : 0.0,
          std::isfinite(r.bestLogOdds) ? fmt::format("{:.6g}", r.bestLogOdds) : "null", q.geometry,
          q.correct ? "true" : "false", q.hasTrueMatch ? "true" : "false", toString(r.decision));
    }
    out.print("\n  ]\n}}\n");
  }
  if (!o.plot.empty()) {
    const std::string label = o.label.empty() ? toString(run.parameters.filter.method) : o.label;
    std::vector<PrSeries> curves = {{fmt::format("{}: recall {:.1f}% at 100% precision, {:.3f} ms",
                                                 label, 100 * e.recallAt100Precision, meanMs),
                                     e.curve}};
    if (other) {
      curves.push_back({fmt::format("{}: recall {:.1f}% at 100% precision, {:.3f} ms", otherName,
                                    100 * other->pr.recallAt100Precision, other->meanMs),
                        other->pr.curve});
    }
    plotPrecisionRecall(o.plot,
                        fmt::format("precision-recall, {} queries ({} with a true match)",
                                    e.queries, e.queriesWithTrueMatch),
                        curves);
  }
}

void addSequenceOptions(CLI::App* c, RunOptions& o, bool requireOut) {
  c->add_option("--model", o.model,
                "model file (with --db: needed to create the database; checked against it)");
  c->add_option("--db", o.db,
                "place database folder: the map is stored there and resumed from it "
                "(observation k is sequence number k of --robot)");
  c->add_option("--durability", o.durability,
                "with --db: synced (each commit on disk before the next query) or batched")
      ->capture_default_str()
      ->check(CLI::IsMember({"synced", "batched"}));
  auto* images = c->add_option("--images", o.images, "folder of images (natural file-name order)");
  auto* words = c->add_option("--words", o.words, "word file of the sequence");
  c->add_option("--ext", o.extensions,
                "image file extensions to read, e.g. --ext jpg (default: all "
                "image types; eval skips its --gt file)")
      ->delimiter(',');
  images->excludes(words);
  words->excludes(images);
  c->add_option("--features", o.features,
                "with --words: the word file's feature file (word, position per feature), for "
                "geometric verification");
  c->add_option("--stride", o.stride,
                "a lower frame rate: every Nth image only, from --stride-offset (eval takes the "
                "ground truth of those images; --reference-count and --tolerance count kept "
                "images)")
      ->capture_default_str();
  c->add_option("--stride-offset", o.strideOffset, "with --stride: the first image kept [0]");
  c->add_option("--reference-count", o.referenceCount,
                "two traversals: the first N images build the map, the others only localize "
                "(eval scores them against places of the first N)");
  c->add_flag("--independent-queries", o.independentQueries,
              "with --reference-count: score each query on its own (by default the queries are "
              "one robot localizing: its belief and verified matches carry to its next query)");
  auto* out = c->add_option("--out", o.out, "PDF per query: CSV rows query,hypothesis,posterior");
  if (requireOut) out->required();
  c->add_option("--top", o.top, "write only the N most likely places per query (0 = all)");
  c->add_option("--decisions", o.decisions, "CSV of the decision taken for each query");
  c->add_option("--mode", o.mode,
                "loop-closure: update the matched place or add a new one; new-place: add every "
                "observation as a new place after scoring it (as openFABMAP's tools)")
      ->capture_default_str()
      ->check(CLI::IsMember({"loop-closure", "new-place"}));
  c->add_option("--robot", o.robot, "robot name the sequence is attributed to")
      ->capture_default_str();
  c->add_option("--threads", o.threads,
                "threads of the likelihood pass and the checks, 0 = every core (results do not "
                "depend on it)")
      ->capture_default_str()
      ->check(CLI::Range(0u, 256u));
  o.parameters.addTo(*c);
}

void checkSequenceSource(const RunOptions& o) {
  if (o.images.empty() == o.words.empty())
    throw Error("give the sequence as --images DIR or --words FILE");
}

}  // namespace

void addRunCommands(CLI::App& app) {
  auto run = std::make_shared<RunOptions>();
  auto* r = app.add_subcommand("run", "run a sequence through the filter and write its PDFs");
  addSequenceOptions(r, *run, true);
  r->add_option("--start", run->start, "first observation to run (0-based)");
  r->add_option("--stop", run->stop, "run observations before this index only");
  r->callback([run] {
    checkSequenceSource(*run);
    const SequenceRun result = runSequence(*run);
    writePdf(result, run->out, run->top);
    if (!run->decisions.empty()) writeDecisions(result, run->decisions);
    spdlog::info("{} queries, {} places -> '{}'", result.queries.size(), result.placeImages.size(),
                 run->out);
  });

  auto ev = std::make_shared<RunOptions>();
  auto* e = app.add_subcommand("eval", "run a sequence and score it against ground truth");
  addSequenceOptions(e, *ev, false);
  e->add_option("--gt", ev->groundTruth,
                "ground truth: N x N image (255 = same place), .mat with 'truth', or CSV of "
                "0-based index pairs")
      ->required();
  e->add_option("--tolerance", ev->tolerance,
                "a match within this many frames of a true match counts as correct")
      ->capture_default_str();
  e->add_option("--rank-strong-inliers", ev->ranking.strongInliers,
                "PR ranking: verified loop closures with at least this many inliers rank above "
                "the other verified ones (0 = one verified tier)")
      ->capture_default_str();
  e->add_option("--rank-by", ev->rankBy,
                "PR ranking within each tier: the best place's log-odds plus the geometric "
                "evidence of its check, passed or failed (-ln NFA), or log-odds alone")
      ->check(CLI::IsMember({"log-odds+geometry", "log-odds"}))
      ->capture_default_str();
  e->add_option("--report", ev->report, "JSON report to write");
  e->add_option("--plot", ev->plot, "precision-recall curve PNG to write");
  e->add_option("--label", ev->label, "legend label of the curve");
  e->add_option("--compare", ev->compare,
                "also run the sequence with this method (dense, full, bailout) "
                "and draw both curves")
      ->check(CLI::IsMember({"dense", "full", "bailout"}));
  e->callback([ev] {
    checkSequenceSource(*ev);
    ev->ranking.geometry = ev->rankBy == "log-odds+geometry";
    if (!ev->db.empty() && !ev->compare.empty())
      throw Error("--compare runs the sequence twice and cannot share one --db");
    SequenceRun result = runSequence(*ev);
    if (!ev->out.empty()) writePdf(result, ev->out, ev->top);
    if (!ev->decisions.empty()) writeDecisions(result, ev->decisions);
    evaluate(*ev, result);
  });
}

}  // namespace fabmap::cli
