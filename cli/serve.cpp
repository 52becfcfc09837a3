// fabmap serve --config FILE: the map server, until SIGINT or SIGTERM.

#include <spdlog/spdlog.h>

#include <atomic>
#include <csignal>

#include "commands.hpp"
#include "fabmap/map_server.hpp"

namespace fabmap::cli {

namespace {

std::atomic<bool> stopRequested{false};

extern "C" void onStopSignal(int) {
  stopRequested.store(true);
}

}  // namespace

void addServeCommand(CLI::App& app) {
  auto config = std::make_shared<std::string>();
  auto* c = app.add_subcommand(
      "serve", "serve the map over DDS (loads or creates it in the configured database)");
  c->add_option("--config", *config, "server configuration (YAML; see deploy/server.yaml)")
      ->required();
  c->callback([config] {
    // First of all, so that a stop asked for while the map loads is a clean stop after it.
    struct sigaction action {};
    action.sa_handler = onStopSignal;
    sigemptyset(&action.sa_mask);
    sigaction(SIGINT, &action, nullptr);
    sigaction(SIGTERM, &action, nullptr);
    const ServerConfig cfg = loadServerConfig(*config);
    MapServer server(cfg);
    server.run(stopRequested);
  });
}

}  // namespace fabmap::cli
