// fabmap: train models, turn images into words, run and score sequences.

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "commands.hpp"
#include "fabmap/types.hpp"

int main(int argc, char** argv) {
  CLI::App app{"fabmap: FAB-MAP appearance-only loop closure (Cummins & Newman)"};
  app.require_subcommand(1);
  std::string level = "info";
  app.add_option("--log-level", level, "trace, debug, info, warn, error or off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  app.parse_complete_callback([&level] {
    auto logger = spdlog::stderr_color_mt("fabmap");
    spdlog::set_default_logger(logger);
    spdlog::set_level(spdlog::level::from_str(level));
    spdlog::set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
  });
  fabmap::cli::addTrainCommand(app);
  fabmap::cli::addWordsCommand(app);
  fabmap::cli::addRunCommands(app);
  fabmap::cli::addSimulateCommand(app);
  fabmap::cli::addBenchCommand(app);
  fabmap::cli::addExplainCommand(app);
  fabmap::cli::addDbCommand(app);
  fabmap::cli::addBenchStoreCommand(app);
  fabmap::cli::addServeCommand(app);
  fabmap::cli::addStreamCommand(app);
  fabmap::cli::addBenchServiceCommand(app);
  fabmap::cli::addRouteCommands(app);
  fabmap::cli::addDenseCopyCommand(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const fabmap::Error& e) {
    spdlog::error("{}", e.what());
    return 1;
  } catch (const std::exception& e) {
    spdlog::critical("unexpected failure: {}", e.what());
    return 2;
  }
  return 0;
}
