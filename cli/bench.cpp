// fabmap bench: filter-update time of the dense, exact sparse (full) and bail-out methods on
// seeded synthetic worlds, in our scale setting and in the anchor's (openFABMAP) setting.
// One run prints the whole table; timings are medians over queries of one run.

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <memory>
#include <numeric>

#include "commands.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/plot.hpp"
#include "fabmap/synthetic.hpp"
#include "fabmap/word_file.hpp"
#include "statistics.hpp"

namespace fabmap::cli {

namespace {

struct BenchOptions {
  std::uint32_t vocabularySize = 10000;
  double words = 300;
  std::vector<std::uint32_t> places = {1000, 10000, 100000};
  std::uint32_t queries = 200, denseQueries = 6, training = 5000, samples = 2000;
  std::uint64_t seed = 1;
  std::string plot, exportDir;
  bool anchor = false, scale = true, fullQueries = true, prune = true, leaderCut = true;
  double epsilon = 1e-5, margin = 15, giveUpShare = BailoutOptions{}.giveUpShare,
         firstCheckPostings = BailoutOptions{}.firstCheckPostings;
  unsigned threads = 0;  // the multi-threaded rows (0 = every core; 1 = none)
};

struct Timed {
  std::vector<double> ms;
};

double maxPosteriorDifference(const FilterResult& a, const FilterResult& b) {
  double d = std::abs(a.newPlacePosterior - b.newPlacePosterior);
  for (std::size_t i = 0; i < a.posterior.size(); ++i)
    d = std::max(d, std::abs(a.posterior[i] - b.posterior[i]));
  return d;
}

// FNV-1a of a vector's bits: equal for results equal to the bit.
std::uint64_t bitsOf(const std::vector<double>& v) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (double x : v) {
    std::uint64_t b;
    std::memcpy(&b, &x, sizeof b);
    for (int k = 0; k < 8; ++k) h = (h ^ ((b >> (8 * k)) & 0xff)) * 0x100000001b3ull;
  }
  return h;
}

// The best hypothesis: a place id, or -1 for the new place.
std::int64_t bestOf(const FilterResult& r) {
  return r.hasBest && r.bestPosterior > r.newPlacePosterior ? static_cast<std::int64_t>(r.best)
                                                            : -1;
}

void scaleSetting(const BenchOptions& o) {
  fmt::print(
      "## Scale setting: V = {}, ~{} words per observation, {} training observations, "
      "sampling set {}, seed {}\n\n",
      o.vocabularySize, o.words, o.training, o.samples, o.seed);
  fmt::print(
      "| places | method | queries | median ms | p99 ms | speed-up vs dense | vs full | "
      "survivors | features/hyp. | bytes/place | best differs | max abs dP |\n");
  fmt::print("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  // Per map size, the bail-out's queries by what its race did: went on (a clear leader: a
  // revisit), gave up at its first check (none: an unseen place, which costs an exact pass), or
  // did not race. The median of all mixes them, and with about half revisits and half unseen
  // places it sits in the tail of one of them.
  struct Kind {
    Timed full, bail;
  };
  struct Kinds {
    std::uint32_t places;
    Kind kind[3];  // 0: the race went on, 1: it gave up, 2: no race (the exact path)
  };
  std::vector<Kinds> byKind;
  std::vector<LineSeries> series(3);
  series[0].label = "dense";
  series[1].label = "full (exact sparse)";
  series[2].label = "bail-out";
  for (std::uint32_t k : o.places) {
    WorldOptions w;
    w.vocabularySize = o.vocabularySize;
    w.wordsPerObservation = o.words;
    w.training = o.training;
    w.places = k;
    w.queries = o.queries;
    w.seed = o.seed;
    spdlog::info("building a world of {} places", k);
    const World world = makeWorld(w);
    ChowLiuTree tree = learnChowLiuTree(world.training, o.vocabularySize);
    const ObservationModel model(std::move(tree), DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
    FilterParameters p;
    p.samples = o.samples;
    p.bailout.epsilon = o.epsilon;
    p.bailout.margin = o.margin;
    p.bailout.prune = o.prune;
    p.bailout.exactLeaderCut = o.leaderCut;
    p.bailout.firstCheckPostings = o.firstCheckPostings;
    p.bailout.giveUpShare = o.giveUpShare;
    LocationFilter filter(model, world.training, p);
    for (const auto& z : world.map) filter.addPlace("map", z);
    const double bytes = static_cast<double>(filter.places().memoryBytes()) / k;

    // Full and bail-out alternate query by query, so both see the same machine load; the
    // results are compared at once and dropped (keeping them all would page-fault the
    // allocator on every query and time that instead).
    Timed full, bail, dense, fullThreads, bailThreads;
    WorkerPool pool(o.threads);
    const bool threaded = pool.threads() > 1;
    Kinds& kinds = byKind.emplace_back();
    kinds.places = k;
    std::size_t differ = 0, threadsDiffer = 0;
    double maxDiff = 0, survivors = 0, features = 0, raced = 0, sure = 0, dropped = 0;
    for (std::size_t q = 0; q < world.queries.size() && q < o.queries; ++q) {
      auto timed = [&](LikelihoodMethod method, Timed& into) {
        filter.setLikelihoodMethod(method);
        const auto start = std::chrono::steady_clock::now();
        FilterResult r = filter.process("query", world.queries[q], Association::LocalizeOnly);
        into.ms.push_back(
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
                .count());
        return r;
      };
      // Alternate which runs first: the second finds the map's postings in cache.
      const bool fullFirst = q % 2 == 1 && o.fullQueries;
      std::uint64_t fullBits = 0, bailBits = 0;
      {
        FilterResult rf;
        if (fullFirst) rf = timed(LikelihoodMethod::Full, full);
        const FilterResult rb = timed(LikelihoodMethod::Bailout, bail);
        if (!fullFirst && (o.fullQueries || q == 0)) rf = timed(LikelihoodMethod::Full, full);
        if (o.fullQueries || q == 0) {
          differ += bestOf(rf) != bestOf(rb);
          maxDiff = std::max(maxDiff, maxPosteriorDifference(rf, rb));
        }
        // Per query, to tell revisits (one survivor or a few) from unseen places apart.
        if (spdlog::should_log(spdlog::level::debug))
          spdlog::debug(
              "query {}: best {}, full {} ms (likelihoods {:.3f}), bail-out {:.3f} ms (search "
              "{:.3f}), {} survivors, "
              "race cost {:.2f} "
              "of the postings ({:.2f} walked, {} hypotheses, {} checked, {} postings){}{}",
              q, bestOf(rb), o.fullQueries || q == 0 ? fmt::format("{:.3f}", full.ms.back()) : "-",
              o.fullQueries || q == 0 ? rf.statistics.milliseconds : 0.0, bail.ms.back(),
              rb.statistics.milliseconds, rb.statistics.survivors,
              rb.statistics.raceCost / std::max<double>(1.0, rb.statistics.postingsWork),
              rb.statistics.postingsWalked / std::max<double>(1.0, rb.statistics.postingsWork),
              rb.statistics.hypotheses, rb.statistics.checkedHypotheses, rb.statistics.postingsWork,
              rb.statistics.raced ? "" : ", exact", rb.statistics.gaveUp ? ", gave up" : "");
        Kind& kind = kinds.kind[!rb.statistics.raced ? 2 : rb.statistics.gaveUp ? 1 : 0];
        kind.bail.ms.push_back(bail.ms.back());
        if (o.fullQueries) kind.full.ms.push_back(full.ms.back());
        fullBits = bitsOf(rf.posterior);
        bailBits = bitsOf(rb.posterior);
        survivors += rb.statistics.survivors;
        raced += rb.statistics.raced;
        sure += static_cast<double>(rb.statistics.surelyDiscarded);
        dropped += static_cast<double>(rb.statistics.hypotheses - rb.statistics.survivors);
        features += rb.statistics.meanFeatures;
      }
      if (threaded) {
        // The same queries with the pass spread over the pool, each result dropped before the
        // next is made (as above): the same numbers to the bit.
        filter.setWorkerPool(&pool);
        if (o.fullQueries || q == 0)
          threadsDiffer += bitsOf(timed(LikelihoodMethod::Full, fullThreads).posterior) != fullBits;
        threadsDiffer +=
            bitsOf(timed(LikelihoodMethod::Bailout, bailThreads).posterior) != bailBits;
        filter.setWorkerPool(nullptr);
      }
      if (q < o.denseQueries) timed(LikelihoodMethod::Dense, dense);
    }
    const double hyp = static_cast<double>(filter.places().size() +
                                           std::min<std::size_t>(o.samples, world.training.size()));
    const double nq = static_cast<double>(bail.ms.size());
    const double mDense = quantile(dense.ms, 0.5), mFull = quantile(full.ms, 0.5),
                 mBail = quantile(bail.ms, 0.5);
    auto row = [&](const char* name, const Timed& t, double med, const std::string& surv,
                   const std::string& feat, const std::string& extra) {
      const std::string vsDense =
          dense.ms.empty() ? std::string("-") : fmt::format("{:.1f}x", mDense / med);
      fmt::print("| {} | {} | {} | {:.3f} | {:.3f} | {} | {:.2f}x | {} | {} | {:.0f} | {} |\n", k,
                 name, t.ms.size(), med, quantile(t.ms, 0.99), vsDense, mFull / med, surv, feat,
                 bytes, extra);
    };
    if (!dense.ms.empty())  // --dense-queries 0: no dense row
      row("dense", dense, mDense, fmt::format("{:.0f}", hyp), fmt::format("{}", o.vocabularySize),
          "- | -");
    row("full", full, mFull, fmt::format("{:.0f}", hyp), fmt::format("{}", o.vocabularySize),
        "- | -");
    row("bailout", bail, mBail,
        fmt::format("{:.1f} (raced {:.0f}%, {:.0f}% of drops sure)", survivors / nq,
                    100 * raced / nq, dropped > 0 ? 100 * sure / dropped : 0.0),
        fmt::format("{:.1f}", features / nq),
        fmt::format("{} of {} | {:.2g}", differ, full.ms.size(), maxDiff));
    if (threaded) {
      const std::string same = threadsDiffer == 0 ? "same PDFs to the bit"
                                                  : fmt::format("{} PDFs differ", threadsDiffer);
      row(fmt::format("full, {} threads", pool.threads()).c_str(), fullThreads,
          quantile(fullThreads.ms, 0.5), fmt::format("{:.0f}", hyp),
          fmt::format("{}", o.vocabularySize), same + " | -");
      row(fmt::format("bailout, {} threads", pool.threads()).c_str(), bailThreads,
          quantile(bailThreads.ms, 0.5), "-", "-", same + " | -");
    }
    std::fflush(stdout);
    series[0].x.push_back(k), series[0].y.push_back(mDense);
    series[1].x.push_back(k), series[1].y.push_back(mFull);
    series[2].x.push_back(k), series[2].y.push_back(mBail);
  }
  fmt::print("\n");
  fmt::print(
      "Bail-out by kind of query (a race that gave up at its first check: no clear leader, an "
      "unseen place):\n\n"
      "| places | queries | kind | full median ms | bail-out median ms | bail-out p99 ms | vs full "
      "|\n|---|---|---|---|---|---|---|\n");
  const char* const kindNames[] = {"raced on (revisits)", "gave up (unseen places)",
                                   "exact path (no race)"};
  for (const Kinds& kinds : byKind) {
    for (int g = 0; g < 3; ++g) {
      const Kind& kind = kinds.kind[g];
      if (kind.bail.ms.empty()) continue;
      const double mBail = quantile(kind.bail.ms, 0.5);
      const std::string mFull = kind.full.ms.empty()
                                    ? std::string("-")
                                    : fmt::format("{:.3f}", quantile(kind.full.ms, 0.5));
      const std::string ratio = kind.full.ms.empty()
                                    ? std::string("-")
                                    : fmt::format("{:.2f}x", quantile(kind.full.ms, 0.5) / mBail);
      fmt::print("| {} | {} | {} | {} | {:.3f} | {:.3f} | {} |\n", kinds.places,
                 kind.bail.ms.size(), kindNames[g], mFull, mBail, quantile(kind.bail.ms, 0.99),
                 ratio);
    }
  }
  fmt::print("\n");
  if (!o.plot.empty()) {
    plotLines(o.plot,
              {fmt::format("median filter update, V = {}, ~{:.0f} words per observation",
                           o.vocabularySize, o.words),
               "places in the map", "milliseconds per update", true, true},
              series);
    spdlog::info("plot written to '{}'", o.plot);
  }
}

// openFABMAP's setting: V = 5000, ~40 words, 2000 training observations as the sampling
// set, 1000 queries each added as a new place after scoring (the map grows 0 -> 999).
void anchorSetting(const BenchOptions& o) {
  WorldOptions w;
  w.vocabularySize = 5000;
  w.wordsPerObservation = 40;
  w.training = 2000;
  w.places = 0;
  w.queries = 1000;
  w.sequence = true;
  w.seed = o.seed;
  const World world = makeWorld(w);
  if (!o.exportDir.empty()) {
    std::filesystem::create_directories(o.exportDir);
    writeWordFile(std::filesystem::path(o.exportDir) / "training.txt",
                  {w.vocabularySize, world.training});
    writeWordFile(std::filesystem::path(o.exportDir) / "queries.txt",
                  {w.vocabularySize, world.queries});
    spdlog::info("anchor world written to '{}' (training.txt, queries.txt)", o.exportDir);
  }
  ChowLiuTree tree = learnChowLiuTree(world.training, w.vocabularySize);
  const ObservationModel model(std::move(tree), DetectorModel{0.39, 0.0}, PlacePrior::Marginal);
  fmt::print(
      "## Anchor setting: V = 5000, ~40 words, 2000 training observations, 1000 queries "
      "added as new places (seed {})\n\n",
      o.seed);
  fmt::print(
      "| method | new place | mean ms | median ms | p99 ms | raced | best differs from full | max "
      "abs dP |\n");
  fmt::print("|---|---|---|---|---|---|---|---|\n");
  struct Run {
    LikelihoodMethod method;
    NewPlaceMethod newPlace;
  };
  // The full runs' answers, kept for the other methods to be compared with: the best and every
  // posterior, in one array sized and written before anything is timed. Keeping each query's
  // FilterResult instead would hand every update fresh memory to fault in (10 us a page on
  // these machines, a quarter of an update here) and time that instead of the update.
  struct Answers {
    std::vector<std::int64_t> best;
    std::vector<double> newPlace;
    std::vector<std::size_t> start;  // of query q's posteriors in `posterior`
    std::vector<double> posterior;
  };
  Answers reference[2];
  for (Answers& a : reference) {
    std::size_t total = 0;
    for (std::size_t q = 0; q < world.queries.size(); ++q) {
      a.start.push_back(total);
      total += q;  // the map holds q places when query q is scored
    }
    a.start.push_back(total);
    a.posterior.assign(total, 0.0);
    a.best.assign(world.queries.size(), 0);
    a.newPlace.assign(world.queries.size(), 0.0);
  }
  for (const Run run : {Run{LikelihoodMethod::Full, NewPlaceMethod::Sampling},
                        Run{LikelihoodMethod::Bailout, NewPlaceMethod::Sampling},
                        Run{LikelihoodMethod::Full, NewPlaceMethod::MeanField},
                        Run{LikelihoodMethod::Bailout, NewPlaceMethod::MeanField},
                        Run{LikelihoodMethod::Dense, NewPlaceMethod::MeanField}}) {
    FilterParameters p;
    p.method = run.method;
    p.newPlace = run.newPlace;
    p.excludeRecent = 0;
    p.bailout.epsilon = o.epsilon;
    p.bailout.margin = o.margin;
    LocationFilter filter(model, world.training, p);
    std::vector<double> ms;
    ms.reserve(world.queries.size());
    double raced = 0;
    Answers& ref = reference[run.newPlace == NewPlaceMethod::Sampling ? 0 : 1];
    const bool isReference = run.method == LikelihoodMethod::Full;
    std::size_t differ = 0;
    double maxDiff = 0;
    for (std::size_t q = 0; q < world.queries.size(); ++q) {
      const auto start = std::chrono::steady_clock::now();
      const FilterResult r = filter.process("robot", world.queries[q], Association::AlwaysNewPlace);
      ms.push_back(
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
              .count());
      raced += r.statistics.raced;
      if (r.posterior.size() != ref.start[q + 1] - ref.start[q])
        throw Error("bench: the anchor map did not grow by one place per query");
      double* const posterior = ref.posterior.data() + ref.start[q];
      if (isReference) {
        ref.best[q] = bestOf(r);
        ref.newPlace[q] = r.newPlacePosterior;
        std::copy(r.posterior.begin(), r.posterior.end(), posterior);
        continue;
      }
      differ += bestOf(r) != ref.best[q];
      double d = std::abs(r.newPlacePosterior - ref.newPlace[q]);
      for (std::size_t i = 0; i < r.posterior.size(); ++i)
        d = std::max(d, std::abs(r.posterior[i] - posterior[i]));
      maxDiff = std::max(maxDiff, d);
    }
    const std::string agreement =
        isReference ? "- | -"
                    : fmt::format("{} of {} | {:.2g}", differ, world.queries.size(), maxDiff);
    fmt::print("| {} | {} | {:.4f} | {:.4f} | {:.4f} | {} | {} |\n", toString(run.method),
               toString(run.newPlace), std::accumulate(ms.begin(), ms.end(), 0.0) / ms.size(),
               quantile(ms, 0.5), quantile(ms, 0.99),
               run.method == LikelihoodMethod::Bailout
                   ? fmt::format("{:.0f}%", 100 * raced / ms.size())
                   : "-",
               agreement);
    std::fflush(stdout);
  }
  fmt::print("\n");
}

}  // namespace

void addBenchCommand(CLI::App& app) {
  auto o = std::make_shared<BenchOptions>();
  auto* c = app.add_subcommand("bench",
                               "time dense, full and bail-out filter updates on synthetic worlds");
  c->add_option("--vocab-size", o->vocabularySize, "V of the scale setting")->capture_default_str();
  c->add_option("--words", o->words, "mean words per observation")->capture_default_str();
  c->add_option("--places", o->places, "map sizes")->delimiter(',')->capture_default_str();
  c->add_option("--queries", o->queries, "queries per map size (full and bail-out)")
      ->capture_default_str();
  c->add_option("--dense-queries", o->denseQueries, "queries per map size for dense")
      ->capture_default_str();
  c->add_option("--training", o->training, "training observations (tree)")->capture_default_str();
  c->add_option("--samples", o->samples, "sampling-set size")->capture_default_str();
  c->add_option("--seed", o->seed, "world seed")->capture_default_str();
  c->add_option("--threads", o->threads,
                "threads of the multi-threaded rows (likelihood pass), 0 = every core, 1 = "
                "no such rows")
      ->capture_default_str()
      ->check(CLI::Range(0u, 256u));
  c->add_option("--epsilon", o->epsilon, "bail-out epsilon")->capture_default_str();
  c->add_option("--margin", o->margin, "bail-out C")->capture_default_str();
  c->add_option("--plot", o->plot, "PNG of median update time against map size");
  c->add_option("--export", o->exportDir, "write the anchor world as word files into this folder");
  c->add_flag("--anchor,!--no-anchor", o->anchor, "also run the anchor (openFABMAP) setting");
  c->add_flag("--scale,!--no-scale", o->scale, "run the scale setting");
  c->add_flag("!--no-full", o->fullQueries, "time one full query only (profiling the bail-out)");
  c->add_option("--give-up-share", o->giveUpShare,
                "the race gives up after a first check that would keep more than this share")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.999));
  c->add_option("--first-check-postings", o->firstCheckPostings,
                "the race's first check after this many postings per hypothesis")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  c->add_flag("!--no-leader-cut", o->leaderCut,
              "bail-out without the cut against the exact score of the sure leader");
  c->add_flag("!--no-prune", o->prune,
              "bail-out by Bennett's bound alone, without the sure (MaxScore) bound");
  c->callback([o] {
    if (o->scale) scaleSetting(*o);
    if (o->anchor || !o->exportDir.empty()) anchorSetting(*o);
  });
}

}  // namespace fabmap::cli
