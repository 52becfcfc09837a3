#include "fabmap/map_client.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>

namespace fabmap {

using Clock = std::chrono::steady_clock;

MapClient::MapClient(ClientOptions options)
    : options_(std::move(options)), endpoints_(options_.domain, options_.partition) {
  if (options_.robot.empty() || options_.robot.size() > wire::kMaxName)
    throw Error(
        fmt::format("robot name '{}' must have 1 to {} bytes", options_.robot, wire::kMaxName));
  requestWriter_ = endpoints_.makeWriter(options_.localizeOnly ? dds::TopicKind::Localize
                                                               : dds::TopicKind::Observation);
  replyReader_ = endpoints_.makeReader(dds::TopicKind::Reply);
  vocabularyReader_ = endpoints_.makeReader(dds::TopicKind::Vocabulary);
  statusReader_ = endpoints_.makeReader(dds::TopicKind::Status);
  waitset_ = dds::Entity(dds::check(dds_create_waitset(endpoints_.participant()), "waitset"));
  repliesReady_ = dds::Entity(
      dds::check(dds_create_readcondition(replyReader_.get(), DDS_ANY_STATE), "read condition"));
  stopCondition_ = dds::Entity(
      dds::check(dds_create_guardcondition(endpoints_.participant()), "guard condition"));
  dds::check(dds_waitset_attach(waitset_.get(), repliesReady_.get(), 0), "waitset attach");
  dds::check(dds_waitset_attach(waitset_.get(), stopCondition_.get(), 1), "waitset attach");
  receiver_ = std::thread([this] { receive(); });
}

MapClient::~MapClient() {
  dds_set_guardcondition(stopCondition_.get(), true);
  receiver_.join();
}

void MapClient::receive() {
  for (;;) {
    dds_attach_t triggered[2];
    const dds_return_t n = dds_waitset_wait(waitset_.get(), triggered, 2, DDS_MSECS(200));
    if (n < 0) {
      spdlog::error("client '{}': waitset failed: {}", options_.robot, dds_strretcode(n));
      return;
    }
    for (dds_return_t i = 0; i < n; ++i)
      if (triggered[i] == 1) return;
    std::vector<wire::ReplyMsg> replies;
    try {
      replies = wire::takeReplies(replyReader_.get());
    } catch (const std::exception& e) {
      // A failed take loses at most these replies: their queries time out and resend.
      spdlog::warn("client '{}': reading replies failed: {}", options_.robot, e.what());
      continue;
    }
    if (replies.empty()) continue;
    std::lock_guard lock(mutex_);
    for (auto& r : replies) {
      // Every client sees every robot's replies; keep those a query of ours waits for.
      Key key{r.robot, r.sequence};
      if (!waiting_.count(key)) continue;
      replies_[key] = std::move(r);
    }
    arrived_.notify_all();
  }
}

void MapClient::waitForServer(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  auto remaining = [&] {
    return std::max(std::chrono::milliseconds(0),
                    std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()));
  };
  auto fail = [&](const char* what) {
    return Error(fmt::format(
        "no map server found on DDS domain {}, partition '{}' within {} ms ({}): is `fabmap "
        "serve` running with the same domain and partition (and CYCLONEDDS_URI)?",
        options_.domain, options_.partition, timeout.count(), what));
  };
  while (!vocabulary_) {
    vocabulary_ = wire::readVocabulary(vocabularyReader_.get());
    if (vocabulary_) break;
    if (Clock::now() >= deadline) throw fail("no vocabulary received");
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (!dds::waitForPublicationMatch(requestWriter_.get(), 1, remaining()))
    throw fail("nobody reads observations");
  if (!dds::waitForSubscriptionMatch(replyReader_.get(), 1, remaining()))
    throw fail("nobody writes replies");
  spdlog::debug("client '{}': server found, vocabulary {} (V = {})", options_.robot,
                formatModelId(vocabulary_->vocabularyId), vocabulary_->size);
}

Vocabulary::ImageWords MapClient::wordsOfImage(const cv::Mat& grey) {
  // FLANN is not safe to call concurrently, and the quantizer is made on first use.
  std::lock_guard lock(quantizerMutex_);
  const wire::VocabularyMsg& v = vocabulary();
  if (v.dimension == 0 || v.centers.empty())
    throw Error(
        "the server's model has no visual vocabulary (trained from word files): send "
        "word ids");
  if (!quantizer_) {
    if (v.centers.size() != static_cast<std::size_t>(v.size) * v.dimension)
      throw Error(fmt::format("the server's vocabulary has {} floats for {} x {}", v.centers.size(),
                              v.size, v.dimension));
    // A server's settings this client cannot extract with are refused.
    FeatureOptions features;
    try {
      features = storedFeatureOptions(v.detector, v.maxFeatures, v.maxImageSize,
                                      v.verificationContrast, v.verificationBelow);
    } catch (const Error& e) {
      throw Error(fmt::format("the server's vocabulary: {}", e.what()));
    }
    cv::Mat centers(static_cast<int>(v.size), static_cast<int>(v.dimension), CV_32F,
                    const_cast<float*>(v.centers.data()));
    quantizer_.emplace(features, centers.clone(), parseQuantizer(v.quantizer));
  }
  return quantizer_->describeImage(grey);
}

wire::ReplyMsg MapClient::send(const wire::ObservationMsg& request) {
  // The server replies under the name it received, truncated to the bound.
  const Key key{request.robot.substr(0, wire::kMaxName), request.sequence};
  {
    std::lock_guard lock(mutex_);
    ++waiting_[key];
  }
  auto done = [&] {
    std::lock_guard lock(mutex_);
    if (--waiting_[key] == 0) {
      waiting_.erase(key);
      replies_.erase(key);
    }
  };
  try {
    for (int attempt = 0; attempt < options_.attempts; ++attempt) {
      if (attempt > 0) ++resends_;
      try {
        wire::write(requestWriter_.get(), request);
      } catch (const dds::DdsError& e) {
        spdlog::warn("client '{}': send of sequence {} failed: {}", options_.robot,
                     request.sequence, e.what());
      }
      std::unique_lock lock(mutex_);
      // Replies are matched by (robot, sequence) only, and any participant may send under
      // any robot name: an ok reply whose decision does not fit the request's mode answers
      // somebody else's request (a localize-only one under our name, say) and is dropped.
      const auto usable = [&] {
        const auto it = replies_.find(key);
        if (it == replies_.end()) return false;
        const wire::ReplyMsg& r = it->second;
        if (r.status != wire::kOk ||
            (request.mode == wire::kLocalizeOnly) == (r.decision == wire::kNone))
          return true;
        spdlog::warn("client '{}': dropped a reply to sequence {} that does not fit its mode",
                     options_.robot, request.sequence);
        replies_.erase(it);
        return false;
      };
      if (arrived_.wait_for(lock, options_.timeout, usable)) {
        wire::ReplyMsg reply = replies_.at(key);
        lock.unlock();
        done();
        return reply;
      }
      spdlog::debug("client '{}': no reply to sequence {} within {} ms, sending again",
                    options_.robot, request.sequence, options_.timeout.count());
    }
  } catch (...) {
    done();
    throw;
  }
  done();
  throw Error(fmt::format("client '{}': no reply to sequence {} after {} attempts of {} ms",
                          options_.robot, request.sequence, options_.attempts,
                          options_.timeout.count()));
}

wire::ReplyMsg MapClient::query(std::uint64_t sequence, Observation words, std::uint8_t mode,
                                std::uint64_t stampNs) {
  Vocabulary::ImageWords image;
  image.words = std::move(words);
  return query(sequence, image, mode, stampNs);
}

wire::ReplyMsg MapClient::query(std::uint64_t sequence, const Vocabulary::ImageWords& image,
                                std::uint8_t mode, std::uint64_t stampNs) {
  if (options_.localizeOnly && mode != wire::kLocalizeOnly)
    throw Error(
        fmt::format("client '{}' was opened for localize-only queries: it cannot add to the map",
                    options_.robot));
  wire::ObservationMsg m;
  m.robot = options_.robot;
  m.sequence = sequence;
  m.vocabularyId = vocabularyId();
  m.mode = mode;
  m.stampNs = stampNs;
  m.words = image.words;
  std::sort(m.words.begin(), m.words.end());
  m.words.erase(std::unique(m.words.begin(), m.words.end()), m.words.end());
  if (!image.features.empty()) wire::setFeatures(m, image.features);
  return send(m);
}

std::future<wire::ReplyMsg> MapClient::queryAsync(std::uint64_t sequence, Observation words,
                                                  std::uint8_t mode) {
  return std::async(std::launch::async, [this, sequence, words = std::move(words), mode] {
    return query(sequence, words, mode);
  });
}

std::optional<wire::StatusMsg> MapClient::status() const {
  return wire::readStatus(statusReader_.get());
}

}  // namespace fabmap
