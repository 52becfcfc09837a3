#pragma once
// The subcommands of the `fabmap` program. Each adds itself to the CLI11 app and returns
// nothing; its callback runs the command and throws fabmap::Error on bad input.

#include <CLI/CLI.hpp>

namespace fabmap::cli {

void addTrainCommand(CLI::App& app);
void addWordsCommand(CLI::App& app);
void addRunCommands(CLI::App& app);  // run and eval
void addSimulateCommand(CLI::App& app);
void addBenchCommand(CLI::App& app);
void addExplainCommand(CLI::App& app);
void addDbCommand(CLI::App& app);  // db stats|check|export|import|backup
void addBenchStoreCommand(CLI::App& app);
void addServeCommand(CLI::App& app);
void addStreamCommand(CLI::App& app);
void addBenchServiceCommand(CLI::App& app);
void addRouteCommands(CLI::App& app);  // make-routes, route-report
void addDenseCopyCommand(CLI::App& app);  // make-dense-copy

}  // namespace fabmap::cli
