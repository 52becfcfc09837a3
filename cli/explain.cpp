// fabmap explain: the bail-out race of one query on real data, as the paper's Fig. 2:
// partial log-likelihoods of several hypotheses against features considered, with the
// discard threshold, in information-gain order and in random order.

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <algorithm>
#include <numeric>
#include <random>

#include "commands.hpp"
#include "fabmap/location_filter.hpp"
#include "fabmap/plot.hpp"
#include "fabmap/race_trace.hpp"
#include "parameters.hpp"
#include "sequence.hpp"

namespace fabmap::cli {

namespace {

struct ExplainOptions {
  std::string model, images, words, out;
  std::size_t query = 0, traced = 6;
  std::vector<std::string> extensions;
  ParameterOptions parameters;
};

void explain(const ExplainOptions& o) {
  const Model model = loadModel(o.model);
  const ModelParameters params = o.parameters.applyTo(model.parameters);
  const ImageSequence seq = o.images.empty() ? readWordSequence(model, o.words)
                                             : quantizeImages(model, o.images, o.extensions);
  if (o.query >= seq.observations.size()) {
    throw Error(fmt::format("--query {} is beyond the {} observations of the sequence", o.query,
                            seq.observations.size()));
  }
  const ObservationModel observationModel(model.tree, params.detector, params.placePrior);
  FilterParameters fp = params.filter;
  fp.method = LikelihoodMethod::Full;
  LocationFilter filter(observationModel, model.samplingSet, fp);
  for (std::size_t k = 0; k < o.query; ++k)
    filter.process("robot", seq.observations[k], Association::AlwaysNewPlace);

  // Hypotheses: the places the query may match (not the robot's most recent) and the
  // sampling-set places of the new-place estimate.
  std::vector<PlaceModel> hypotheses;
  std::vector<std::string> labels;
  const std::size_t eligible = o.query > fp.excludeRecent ? o.query - fp.excludeRecent : 0;
  for (PlaceId i = 0; i < eligible; ++i) {
    hypotheses.push_back(filter.places().place(i));
    labels.push_back(fmt::format("place {} ({})", i, seq.names[i]));
  }
  const std::size_t samples = fp.samples
                                  ? std::min<std::size_t>(fp.samples, model.samplingSet.size())
                                  : model.samplingSet.size();
  for (std::size_t s = 0; s < samples; ++s) {
    hypotheses.push_back(placeFromObservation(model.samplingSet[s]));
    labels.push_back(fmt::format("sample {}", s));
  }
  const Observation& z = seq.observations[o.query];

  // Trace the best hypotheses at the end and a few others drawn at random.
  BailoutOptions first = fp.bailout;
  first.order = FeatureOrder::InformationGain;
  const RaceTrace full = traceRace(observationModel, hypotheses, z, first, {});
  std::vector<std::size_t> byFinal(hypotheses.size());
  std::iota(byFinal.begin(), byFinal.end(), 0);
  std::sort(byFinal.begin(), byFinal.end(), [&](std::size_t a, std::size_t b) {
    return full.finalLogLikelihood[a] > full.finalLogLikelihood[b];
  });
  std::vector<std::size_t> traced(byFinal.begin(),
                                  byFinal.begin() + std::min<std::size_t>(3, byFinal.size()));
  std::mt19937_64 rng(7);
  while (traced.size() < std::min(o.traced, hypotheses.size())) {
    const std::size_t pick =
        byFinal[std::uniform_int_distribution<std::size_t>(3, byFinal.size() - 1)(rng)];
    if (std::find(traced.begin(), traced.end(), pick) == traced.end()) traced.push_back(pick);
  }

  for (FeatureOrder order : {FeatureOrder::InformationGain, FeatureOrder::Random}) {
    BailoutOptions b = fp.bailout;
    b.order = order;
    const RaceTrace t = traceRace(observationModel, hypotheses, z, b, traced);
    const std::size_t v = t.threshold.size() - 1;
    const std::size_t step = std::max<std::size_t>(1, v / 600);
    std::vector<LineSeries> series;
    for (std::size_t k = 0; k < traced.size(); ++k) {
      LineSeries s;
      s.label = t.discardedAt[k] < v ? fmt::format("{}: dropped after {} features",
                                                   labels[traced[k]], t.discardedAt[k])
                                     : fmt::format("{}: survives", labels[traced[k]]);
      for (std::size_t n = 0; n <= v; n += step) {
        s.x.push_back(static_cast<double>(n));
        s.y.push_back(t.partial[k][n]);
      }
      series.push_back(std::move(s));
    }
    LineSeries threshold;
    threshold.label =
        fmt::format("threshold: leader - Delta_n - C (eps {:g}, C {:g})", b.epsilon, b.margin);
    threshold.dashed = true;
    for (std::size_t n = 0; n <= v; n += step) {
      threshold.x.push_back(static_cast<double>(n));
      threshold.y.push_back(t.threshold[n]);
    }
    series.push_back(std::move(threshold));
    const std::string png = fmt::format("{}-{}.png", o.out, toString(order));
    plotLines(png,
              {fmt::format("query {} ({}), {} hypotheses, {} order", o.query, seq.names[o.query],
                           hypotheses.size(), toString(order)),
               "features considered", "partial log-likelihood (nats)", false, false, true},
              series);
    std::size_t dropped = 0;
    for (std::size_t k = 0; k < traced.size(); ++k) dropped += t.discardedAt[k] < v;
    spdlog::info("{}: {} of {} traced hypotheses dropped -> '{}'", toString(order), dropped,
                 traced.size(), png);
  }
}

}  // namespace

void addExplainCommand(CLI::App& app) {
  auto o = std::make_shared<ExplainOptions>();
  auto* c =
      app.add_subcommand("explain", "plot the bail-out race of one query (the paper's Fig. 2)");
  c->add_option("--model", o->model, "model file")->required();
  auto* images = c->add_option("--images", o->images, "folder of images");
  auto* words = c->add_option("--words", o->words, "word file");
  images->excludes(words);
  c->add_option("--ext", o->extensions, "image file extensions to read")->delimiter(',');
  c->add_option("--query", o->query, "0-based index of the query to explain")->required();
  c->add_option("--traced", o->traced, "hypotheses drawn (the 3 best and others at random)")
      ->capture_default_str();
  c->add_option("--out", o->out,
                "output prefix: writes PREFIX-information-gain.png and PREFIX-random.png")
      ->required();
  o->parameters.addTo(*c);
  c->callback([o, images, words] {
    if (images->count() == 0 && words->count() == 0)
      throw Error("explain needs --images DIR or --words FILE");
    explain(*o);
  });
}

}  // namespace fabmap::cli
