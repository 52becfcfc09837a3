#pragma once
// The map server's read-only web face: an embedded HTTP server (cpp-httplib) that serves
//
//   GET /                   one page, everything in the binary (no external assets)
//   GET /metrics            Prometheus text format (version 0.0.4)
//   GET /api/status         the server, the map, counters, latency percentiles
//   GET /api/robots         one entry per robot
//   GET /api/places/{id}    one place: creator, observations, words, loop closures
//   GET /api/recent?n=N     the last N replies (N <= the configured `recent`)
//   GET /api/graph?limit=N  the last N places and the loop closures among them
//   GET /api/history        places made per robot over time (one point a second)
//
// from the snapshots the worker publishes (map_view.hpp): nothing here reads the map or
// waits for the worker. JSON schemas: docs/WEB.md.
//
// Limits, so that a viewer cannot starve the robots: at most `maxConnections` requests are
// served at once and `maxQueued` wait, later connections get 503; every client address has a
// token bucket (`ratePerSecond`, `burst`; 429 beyond); a request line or header line over
// 8 KiB (the library's limit) or a body over 1 KiB is refused; connections are not kept
// alive. The number of header lines is not bounded by cpp-httplib 0.11.4: untrusted clients
// belong behind a proxy (docs/SECURITY.md). With a token every path but `/` needs "Authorization:
// Bearer <token>" (compared in constant time); the page itself holds no data and takes the token
// from its URL fragment.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include "fabmap/map_view.hpp"

namespace httplib {
class Server;
}

namespace fabmap {

struct HttpOptions {
  bool enabled = false;
  std::string address = "127.0.0.1";
  std::uint16_t port = 8080;  // 0: any free port (see HttpView::port)
  std::string token;          // empty: no token
  std::size_t maxConnections = 4;
  std::size_t maxQueued = 32;
  double ratePerSecond = 50.0;
  double burst = 100.0;
  std::size_t recent = 50;  // replies kept for /api/recent
};

// Renderings of a snapshot, free of HTTP (tested on their own).
std::string metricsText(const ViewSnapshot& s);
std::string statusJson(const ViewSnapshot& s);
std::string robotsJson(const ViewSnapshot& s);
// nullopt when the map has no such place.
std::optional<std::string> placeJson(const ViewSnapshot& s, std::uint32_t id);
std::string recentJson(const ViewSnapshot& s, std::size_t n);
std::string graphJson(const ViewSnapshot& s, std::size_t limit);
std::string historyJson(const ViewSnapshot& s);
// Equal strings, in a time that depends on their lengths only.
bool constantTimeEqual(const std::string& a, const std::string& b);

class HttpView {
 public:
  // Binds and starts serving at once; throws Error naming the address when it cannot bind.
  HttpView(const HttpOptions& options, const SnapshotBox& snapshots);
  ~HttpView();
  HttpView(const HttpView&) = delete;
  HttpView& operator=(const HttpView&) = delete;

  std::uint16_t port() const { return port_; }

 private:
  class Limits;
  HttpOptions options_;
  const SnapshotBox& snapshots_;
  std::unique_ptr<Limits> limits_;
  std::unique_ptr<httplib::Server> server_;
  std::uint16_t port_ = 0;
  std::thread thread_;
};

}  // namespace fabmap
