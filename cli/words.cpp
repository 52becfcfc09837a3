// fabmap words: the word occurrences of each image of a folder, in the plain word format.

#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "fabmap/image_folder.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/progress.hpp"
#include "fabmap/word_file.hpp"
#include "sequence.hpp"

namespace fabmap::cli {

void addWordsCommand(CLI::App& app) {
  struct Options {
    std::string model, images, out, featuresOut;
    std::vector<std::string> extensions;
  };
  auto o = std::make_shared<Options>();
  auto* c = app.add_subcommand("words", "quantize a folder of images into a word file");
  c->add_option("--model", o->model, "model file with a vocabulary")->required();
  c->add_option("--images", o->images, "folder of images (natural file-name order)")->required();
  c->add_option("--out", o->out, "word file to write")->required();
  c->add_option("--features-out", o->featuresOut,
                "also write each image's features (word, position) for geometric verification");
  c->add_option("--ext", o->extensions, "image file extensions to read, e.g. --ext jpg")
      ->delimiter(',');
  c->callback([o] {
    const Model model = loadModel(o->model);
    const ImageSequence seq = quantizeImages(model, o->images, o->extensions);
    writeWordFile(o->out, WordData{model.vocabularySize(), seq.observations});
    if (!o->featuresOut.empty()) writeFeatureFile(o->featuresOut, seq.features);
    spdlog::info("{} images -> '{}'", seq.observations.size(), o->out);
  });
}

}  // namespace fabmap::cli
