// fabmap run / fabmap eval: a sequence through the filter, and its score against ground truth.

#include <fmt/format.h>
#include <fmt/os.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <chrono>
#include <numeric>
#include <optional>

#include "commands.hpp"
#include "fabmap/evaluation.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/persistent_map.hpp"
#include "fabmap/progress.hpp"
#include "parameters.hpp"
#include "sequence.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

struct RunOptions {
  std::string model, images, words, out, decisions, mode = "loop-closure", robot = "robot";
  std::size_t top = 0;
  // Persistence: the map lives in this database; observation k of the sequence is the
  // robot's sequence number k, so a second run over the same sequence resumes it.
  std::string db, durability = "synced";
  std::size_t start = 0;
  std::optional<std::size_t> stop;
  std::vector<std::string> extensions;
  // eval only
  std::string groundTruth, report, plot, label, compare;
  ParameterOptions parameters;
};

struct QueryRecord {
  FilterResult result;
  double updateMs;
};

struct SequenceRun {
  Model model;
  ModelParameters parameters;
  ImageSequence sequence;
  std::vector<QueryRecord> queries;
  std::vector<std::vector<std::size_t>> placeImages;  // images folded into each place
  std::vector<double> updateMs;
  std::shared_ptr<PersistentMap> map;  // with --db
  std::size_t first = 0;               // sequence index of queries[0] (--start)
};

SequenceRun loadSequence(const RunOptions& o) {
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
  run.sequence = o.images.empty() ? readWordSequence(run.model, o.words)
                                  : quantizeImages(run.model, o.images, o.extensions,
                                                   {std::filesystem::path(o.groundTruth)});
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
  return r;
}

// Runs run.sequence through a new filter, or through run.map (then observations before
// --start are skipped, those already stored give their stored answers); fills the queries
// and places of `run`.
void runFilter(const RunOptions& o, SequenceRun& run) {
  run.queries.clear();
  run.placeImages.clear();
  run.updateMs.clear();
  const Association mode = parseAssociation(o.mode);
  const ObservationModel observationModel(run.model.tree, run.parameters.detector,
                                          run.parameters.placePrior);
  std::optional<LocationFilter> filter;
  if (run.map) {
    // Images of this robot already in the map: its sequence numbers are image indexes.
    const auto& map = *run.map;
    run.placeImages.resize(map.filter().places().size());
    map.store().forEachObservation([&](const StoredObservation& s) {
      if (s.robot == o.robot && s.result.place < run.placeImages.size())
        run.placeImages[s.result.place].push_back(s.sequence);
    });
  } else {
    filter.emplace(observationModel, run.model.samplingSet, run.parameters.filter);
  }
  const std::size_t n = run.sequence.observations.size();
  const std::size_t stop = std::min(n, o.stop.value_or(n));
  if (o.start > stop) throw Error(fmt::format("--start {} is after --stop {}", o.start, stop));
  spdlog::info("running observations {}..{} of {}, mode {}, new place by {}{}", o.start, stop, n,
               toString(mode), toString(run.parameters.filter.newPlace),
               run.map ? fmt::format(", map in '{}'", o.db) : "");
  run.first = o.start;
  ProgressBar bar("filter", stop - o.start);
  for (std::size_t k = o.start; k < stop; ++k) {
    const auto start = std::chrono::steady_clock::now();
    FilterResult r;
    bool repeated = false;
    if (run.map) {
      MapAnswer a = run.map->process(o.robot, k, run.sequence.observations[k], mode);
      repeated = a.repeated;
      r = repeated ? storedResult(a.observation.result) : std::move(*a.result);
    } else {
      r = filter->process(o.robot, run.sequence.observations[k], mode);
    }
    const double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (r.place >= run.placeImages.size()) run.placeImages.resize(r.place + 1);
    auto& images = run.placeImages[r.place];
    if (!repeated) images.push_back(k);
    if (r.decision == Decision::LoopClosure && !repeated) {
      spdlog::info("{}: loop closure with place {} (image {}), p = {:.4f}", run.sequence.names[k],
                   r.place, images.front() < n ? run.sequence.names[images.front()] : "?",
                   r.bestPosterior);
    }
    run.updateMs.push_back(ms);
    run.queries.push_back({std::move(r), ms});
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
  out.print("query,image,decision,place,best_place,best_posterior,new_place_posterior,update_ms\n");
  for (std::size_t k = 0; k < run.queries.size(); ++k) {
    const FilterResult& r = run.queries[k].result;
    out.print("{},{},{},{},{},{:.9g},{:.9g},{:.4f}\n", k + run.first,
              run.sequence.names[k + run.first], toString(r.decision), r.place,
              r.hasBest ? std::to_string(r.best) : "", r.hasBest ? r.bestPosterior : 0.0,
              r.newPlacePosterior, run.queries[k].updateMs);
  }
}

std::string jsonString(const std::string& s) {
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

struct Score {
  std::vector<QueryOutcome> outcomes;
  PrEvaluation pr;
  double meanMs = 0;
  std::size_t loops = 0;
};

Score scoreRun(const SequenceRun& run, const GroundTruth& gt) {
  const std::size_t n = run.queries.size();
  std::vector<QueryOutcome> outcomes(n);
  for (std::size_t k = 0; k < n; ++k) {
    const FilterResult& r = run.queries[k].result;
    QueryOutcome& q = outcomes[k];
    q.hasTrueMatch = gt.hasEarlierMatch(k);
    q.hasCandidate = r.hasBest;
    q.posterior = r.bestPosterior;
    q.score = r.bestLogOdds;
    if (r.hasBest) {
      const auto& images = run.placeImages[r.best];
      q.correct = std::any_of(images.begin(), images.end(),
                              [&](std::size_t j) { return j < k && gt.same(k, j); });
    }
  }
  Score score;
  score.pr = evaluatePrecisionRecall(outcomes);
  score.outcomes = std::move(outcomes);
  score.meanMs =
      std::accumulate(run.updateMs.begin(), run.updateMs.end(), 0.0) / std::max<std::size_t>(1, n);
  for (const auto& q : run.queries) score.loops += q.result.decision == Decision::LoopClosure;
  return score;
}

void evaluate(const RunOptions& o, SequenceRun& run) {
  const std::size_t n = run.queries.size();
  const GroundTruth gt = loadGroundTruth(o.groundTruth, n);
  const Score score = scoreRun(run, gt);
  const PrEvaluation& e = score.pr;
  const auto& outcomes = score.outcomes;
  const double meanMs = score.meanMs;
  const std::size_t loops = score.loops;
  spdlog::info(
      "{} queries, {} with a true match: recall at 100% precision {:.1f}% (threshold {:.4g}), "
      "mean update {:.3f} ms, {} places",
      e.queries, e.queriesWithTrueMatch, 100 * e.recallAt100Precision, e.thresholdAt100Precision,
      meanMs, run.placeImages.size());

  // The same sequence through another method, for a side-by-side comparison.
  std::optional<Score> other;
  std::string otherName;
  if (!o.compare.empty()) {
    SequenceRun second = run;
    second.parameters.filter.method = parseLikelihoodMethod(o.compare);
    otherName = o.compare;
    runFilter(o, second);
    other = scoreRun(second, gt);
    spdlog::info("{}: recall at 100% precision {:.1f}%, mean update {:.3f} ms, {} places",
                 o.compare, 100 * other->pr.recallAt100Precision, other->meanMs,
                 second.placeImages.size());
  }

  if (!o.report.empty()) {
    auto out = fmt::output_file(o.report);
    out.print("{{\n");
    out.print("  \"queries\": {},\n", e.queries);
    out.print("  \"queries_with_true_match\": {},\n", e.queriesWithTrueMatch);
    out.print("  \"recall_at_100_precision\": {:.6f},\n", e.recallAt100Precision);
    // Thresholds are on the best place's log-odds (ln p / (1 - p)).
    out.print("  \"log_odds_threshold_at_100_precision\": {:.9g},\n", e.thresholdAt100Precision);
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
    double hyp = 0, surv = 0, feat = 0, act = 0, raced = 0;
    for (const auto& q : run.queries) {
      raced += q.result.statistics.raced;
      hyp += q.result.statistics.hypotheses;
      surv += q.result.statistics.survivors;
      feat += q.result.statistics.meanFeatures;
      act += q.result.statistics.activeWords;
    }
    const double nq = std::max<double>(1.0, static_cast<double>(n));
    out.print(
        "  \"search\": {{\"mean_hypotheses\": {:.3f}, \"mean_survivors\": {:.3f}, "
        "\"mean_features_per_hypothesis\": {:.3f}, \"mean_active_words\": {:.3f}, "
        "\"raced_fraction\": {:.3f}}},\n",
        hyp / nq, surv / nq, feat / nq, act / nq, raced / nq);
    out.print("  \"mode\": {},\n", jsonString(o.mode));
    out.print("  \"new_place\": {},\n", jsonString(toString(run.parameters.filter.newPlace)));
    out.print("  \"places\": {},\n", run.placeImages.size());
    out.print("  \"loop_closures\": {},\n", loops);
    out.print("  \"vocabulary_size\": {},\n", run.model.vocabularySize());
    out.print("  \"model\": {},\n", jsonString(run.model.description));
    out.print("  \"ground_truth\": {},\n", jsonString(o.groundTruth));
    if (other) {
      out.print(
          "  \"comparison\": {{\"method\": {}, \"recall_at_100_precision\": {:.6f}, "
          "\"mean_update_ms\": {:.6f}, \"loop_closures\": {}}},\n",
          jsonString(otherName), other->pr.recallAt100Precision, other->meanMs, other->loops);
    }
    out.print("  \"pr_curve\": [");
    for (std::size_t i = 0; i < e.curve.size(); ++i) {
      out.print("{}\n    {{\"log_odds\": {:.9g}, \"precision\": {:.6f}, \"recall\": {:.6f}}}",
                i ? "," : "", e.curve[i].threshold, e.curve[i].precision, e.curve[i].recall);
    }
    out.print("\n  ],\n  \"best_matches\": [");
    for (std::size_t k = 0; k < n; ++k) {
      const FilterResult& r = run.queries[k].result;
      out.print(
          "{}\n    {{\"query\": {}, \"image\": {}, \"best_place\": {}, \"posterior\": {:.6g}, "
          "\"correct\": {}, \"has_true_match\": {}, \"decision\": \"{}\"}}",
          k ? "," : "", k, jsonString(run.sequence.names[k]),
          r.hasBest ? std::to_string(r.best) : "null", r.bestPosterior,
          outcomes[k].correct ? "true" : "false", outcomes[k].hasTrueMatch ? "true" : "false",
          toString(r.decision));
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
  e->add_option("--report", ev->report, "JSON report to write");
  e->add_option("--plot", ev->plot, "precision-recall curve PNG to write");
  e->add_option("--label", ev->label, "legend label of the curve");
  e->add_option("--compare", ev->compare,
                "also run the sequence with this method (dense, full, bailout) "
                "and draw both curves")
      ->check(CLI::IsMember({"dense", "full", "bailout"}));
  e->callback([ev] {
    checkSequenceSource(*ev);
    if (!ev->db.empty() && !ev->compare.empty())
      throw Error("--compare runs the sequence twice and cannot share one --db");
    SequenceRun result = runSequence(*ev);
    if (!ev->out.empty()) writePdf(result, ev->out, ev->top);
    if (!ev->decisions.empty()) writeDecisions(result, ev->decisions);
    evaluate(*ev, result);
  });
}

}  // namespace fabmap::cli
