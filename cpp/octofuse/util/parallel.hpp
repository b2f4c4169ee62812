// The core's one way to run work on several threads: a pool of worker threads started once
// per process (on first use, grown to the largest request) and kept, so an insertion starts
// no thread. Never calls std::terminate.
#pragma once

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <vector>

namespace octofuse {

/// One runParallel call as the pool sees it: indices handed out one at a time to whichever
/// thread (the caller or a worker) asks next.
struct ParallelJob {
  std::size_t n = 0;
  std::function<void(std::size_t)> work;
  std::atomic<std::size_t> next{0};
  std::size_t wanted = 0;   ///< workers that may still join (guarded by the pool's mutex)
  std::size_t active = 0;   ///< workers inside run() (guarded by the pool's mutex)
  std::vector<std::exception_ptr> errors;
  /// Runs indices until none is left; exceptions are kept by index.
  void run() noexcept {
    for (std::size_t t = next++; t < n; t = next++) {
      try {
        work(t);
      } catch (...) {
        errors[t] = std::current_exception();
      }
    }
  }
};

class ThreadPool {
 public:
  /// The process's pool (never destroyed: its threads end with the process).
  static ThreadPool& instance();
  /// Workers started so far.
  std::size_t size();
  /// Runs job.run() on the calling thread and on up to `helpers` workers; returns when every
  /// index has run and no worker still holds the job.
  void run(ParallelJob& job, std::size_t helpers);

 private:
  ThreadPool() = default;
  void grow(std::size_t workers);  // with mutex_ held
  void workerLoop();
  static void afterFork();
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::deque<ParallelJob*> queue_;
  std::size_t workers_ = 0;
};

/// Calls work(t) for t = 0..n-1, on the calling thread and the pool's workers; returns when
/// all have run, rethrowing the first exception (by index) afterwards. Which thread runs an
/// index is not fixed: work(t) must depend on t only. Called from a worker (nested
/// parallelism), or when no worker can be started (the system's thread limit), every index
/// runs on the calling thread, in order: callers get the same result either way.
template <typename Work>
void runParallel(std::size_t n, Work&& work) {
  if (n == 0) return;
  ParallelJob job;
  job.n = n;
  job.work = [&work](std::size_t t) { work(t); };
  job.errors.resize(n);
  ThreadPool::instance().run(job, n - 1);
  for (auto& e : job.errors)
    if (e) std::rethrow_exception(e);
}

/// Calls work(from, to) on the blocks [from, to) of `block` indices that cover [0, n), on up to
/// `threads` threads (blocks handed out in order to whichever thread asks next).
template <typename Work>
void forBlocks(std::size_t n, int threads, std::size_t block, Work&& work) {
  const std::size_t blocks = (n + block - 1) / block;
  const std::size_t workers =
      std::max<std::size_t>(1, std::min<std::size_t>(static_cast<std::size_t>(std::max(threads, 1)), blocks));
  std::atomic<std::size_t> next{0};
  runParallel(workers, [&](std::size_t) {
    for (std::size_t b = next++; b < blocks; b = next++)
      work(b * block, std::min(n, (b + 1) * block));
  });
}

}  // namespace octofuse
