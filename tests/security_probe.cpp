// A passive participant for tests/security.sh: joins the domain with whatever CYCLONEDDS_URI
// says (no security, a rogue CA, a valid identity) and counts what it can read of the
// service for a while. Prints "replies R vocabulary V status S".
// Usage: security_probe DOMAIN SECONDS
//        security_probe DOMAIN write-log: tries to write on the servers' replication log;
//        prints "log refused: <reason>" or "log written" (exit status 0 either way)

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <thread>

#include "fabmap/dds.hpp"
#include "fabmap/wire.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: security_probe DOMAIN SECONDS\n");
    return 2;
  }
  try {
    using namespace fabmap;
    dds::Endpoints endpoints(std::atoi(argv[1]), "fabmap");
    if (std::string(argv[2]) == "write-log") {
      try {
        dds::Entity log = endpoints.makeWriter(dds::TopicKind::Log);
        wire::LogEntryMsg forged;
        forged.server = "intruder";
        forged.index = 0;
        wire::write(log.get(), forged);
        std::printf("log written\n");
      } catch (const dds::DdsError& e) {
        std::printf("log refused: %s\n", e.what());
      }
      return 0;
    }
    dds::Entity replies = endpoints.makeReader(dds::TopicKind::Reply);
    dds::Entity vocabulary = endpoints.makeReader(dds::TopicKind::Vocabulary);
    dds::Entity status = endpoints.makeReader(dds::TopicKind::Status);
    std::size_t r = 0, v = 0, s = 0;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(std::atoi(argv[2]));
    while (std::chrono::steady_clock::now() < until) {
      r += wire::takeReplies(replies.get()).size();
      v = std::max<std::size_t>(v, wire::readVocabulary(vocabulary.get()).has_value());
      s = std::max<std::size_t>(s, wire::readStatus(status.get()).has_value());
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    std::printf("replies %zu vocabulary %zu status %zu\n", r, v, s);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "security_probe: %s\n", e.what());
    return 1;
  }
}
