#pragma once
// The robot side of the service: join the server's DDS domain and partition, wait for it
// and its vocabulary, turn images into words locally, send observations and get replies.
//
// query() sends and waits for the reply; when none comes within the timeout it sends the
// same (robot, sequence) again, which is safe: the server answers a repeat with the stored
// reply and changes nothing. That is what carries a robot through a server restart.
// Threads: call waitForServer() first, from one thread; after it, query(), queryAsync(),
// wordsOfImage() and status() may be called from several threads (each query waits for its
// own reply). Futures from queryAsync() must be waited for before the client is destroyed.

#include <chrono>
#include <condition_variable>
#include <future>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <opencv2/core.hpp>

#include "fabmap/dds.hpp"
#include "fabmap/model_io.hpp"
#include "fabmap/vocabulary.hpp"
#include "fabmap/wire.hpp"

namespace fabmap {

struct ClientOptions {
  dds_domainid_t domain = 0;
  std::string partition = "fabmap";
  std::string robot;                        // required; at most 64 bytes
  std::chrono::milliseconds timeout{1000};  // per attempt
  int attempts = 30;                        // sends of one request before giving up
  // Requests go on fabmap_localize and query() refuses map-changing ones: a robot whose DDS
  // Security permissions grant only localize-only queries (deploy/security/) needs this, as
  // it may not even create the fabmap_observation topic.
  bool localizeOnly = false;
};

class MapClient {
 public:
  explicit MapClient(ClientOptions options);
  ~MapClient();
  MapClient(const MapClient&) = delete;
  MapClient& operator=(const MapClient&) = delete;

  // Waits for the server's vocabulary and for the request and reply topics to be matched.
  // Throws Error on timeout, naming the domain and partition.
  void waitForServer(std::chrono::milliseconds timeout);
  const wire::VocabularyMsg& vocabulary() const { return vocabulary_.value(); }
  std::uint64_t vocabularyId() const { return vocabulary().vocabularyId; }

  // The words of a grey image by the server's vocabulary, extracted exactly as the server's
  // model was trained (detector, feature count, image size), with each kept feature's word
  // and position for the server's geometric verification. Error when the server has no
  // visual vocabulary (models trained from word files).
  Vocabulary::ImageWords wordsOfImage(const cv::Mat& grey);

  // Sends `words` (sorted here) as observation `sequence` and waits for the reply; resends
  // after each timeout. Throws Error after `attempts` sends without a reply. The reply may
  // carry an error status: that is the server's answer, not a failure of the call.
  wire::ReplyMsg query(std::uint64_t sequence, Observation words,
                       std::uint8_t mode = wire::kLocalizeAndAdd, std::uint64_t stampNs = 0);
  // The same with the image's features (geometric verification of loop closures).
  wire::ReplyMsg query(std::uint64_t sequence, const Vocabulary::ImageWords& image,
                       std::uint8_t mode = wire::kLocalizeAndAdd, std::uint64_t stampNs = 0);
  std::future<wire::ReplyMsg> queryAsync(std::uint64_t sequence, Observation words,
                                         std::uint8_t mode = wire::kLocalizeAndAdd);
  // Sends a raw request as it is (tests of malformed input) and waits as query() does.
  wire::ReplyMsg send(const wire::ObservationMsg& request);

  std::uint64_t resends() const { return resends_; }
  std::optional<wire::StatusMsg> status() const;

 private:
  void receive();

  ClientOptions options_;
  dds::Endpoints endpoints_;
  dds::Entity requestWriter_, replyReader_, vocabularyReader_, statusReader_;
  dds::Entity waitset_, repliesReady_, stopCondition_;
  std::optional<wire::VocabularyMsg> vocabulary_;
  std::mutex quantizerMutex_;
  std::optional<Vocabulary> quantizer_;
  std::mutex mutex_;
  std::condition_variable arrived_;
  using Key = std::pair<std::string, std::uint64_t>;  // robot, sequence
  std::map<Key, wire::ReplyMsg> replies_;             // arrived, not yet collected
  std::map<Key, int> waiting_;                        // requests a query waits for
  std::atomic<std::uint64_t> resends_{0};
  std::thread receiver_;
};

}  // namespace fabmap
