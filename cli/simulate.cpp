// fabmap simulate: word data sampled from a random Chow-Liu model, for timing and tests.

#include <spdlog/spdlog.h>
#include <cmath>

#include "commands.hpp"
#include "fabmap/synthetic.hpp"
#include "fabmap/word_file.hpp"

namespace fabmap::cli {

void addSimulateCommand(CLI::App& app) {
  struct Options {
    std::uint32_t vocabularySize = 10000, observations = 5000;
    double wordsPerObservation = 300;
    std::uint64_t seed = 1;
    std::string out;
  };
  auto o = std::make_shared<Options>();
  auto* c =
      app.add_subcommand("simulate", "write observations sampled from a random Chow-Liu model");
  c->add_option("--vocab-size", o->vocabularySize, "V")
      ->capture_default_str()
      ->check(CLI::Range(2u, 10000000u));
  c->add_option("--observations", o->observations, "N")->capture_default_str();
  c->add_option("--words-per-observation", o->wordsPerObservation, "mean present words")
      ->capture_default_str();
  c->add_option("--seed", o->seed, "random seed")->capture_default_str();
  c->add_option("--out", o->out, "word file to write")->required();
  c->callback([o] {
    const SyntheticTreeOptions t =
        optionsForWordsPerObservation(o->vocabularySize, o->wordsPerObservation);
    std::mt19937_64 rng(o->seed);
    const ChowLiuTree tree = randomChowLiuTree(o->vocabularySize, rng, t);
    WordData data{o->vocabularySize, sampleObservations(tree, o->observations, rng)};
    writeWordFile(o->out, data);
    spdlog::info("{} observations over V = {} -> '{}'", data.observations.size(), o->vocabularySize,
                 o->out);
  });
}

}  // namespace fabmap::cli
