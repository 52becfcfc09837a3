#pragma once
// A fixed set of threads that share the chunks of one loop at a time, the caller's thread
// among them: what the exact likelihood pass uses to spread its places over the machine's
// cores. One loop runs at a time (run() calls from several threads take turns).

#include <condition_variable>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace fabmap {

// Work (postings and places a loop visits) below which sharing it out does not pay: such a
// loop takes tens of microseconds, about what waking the threads costs.
inline constexpr std::size_t kWorkWorthSharing = 1 << 16;

class WorkerPool {
 public:
  // `threads` in all, the caller's included: 0 = every core the machine has, 1 = no extra
  // thread (run() then calls the body in order on the caller's thread).
  explicit WorkerPool(unsigned threads = 0);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  unsigned threads() const { return static_cast<unsigned>(workers_.size()) + 1; }

  // Calls body(c) once for every c in [0, chunks), spread over the threads, and returns when
  // all have returned. The first exception a body throws is rethrown here (after the others
  // finished).
  void run(std::size_t chunks, const std::function<void(std::size_t)>& body);

 private:
  void work();
  void drain();  // takes chunks of the current loop until none is left

  std::vector<std::thread> workers_;
  std::mutex runMutex_;  // one loop at a time
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(std::size_t)>* body_ = nullptr;
  std::size_t chunks_ = 0, next_ = 0, finished_ = 0;
  std::uint64_t generation_ = 0;
  std::exception_ptr error_;
  bool stop_ = false;
};

}  // namespace fabmap
