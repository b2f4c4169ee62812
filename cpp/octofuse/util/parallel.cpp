#include "octofuse/util/parallel.hpp"

#include "octofuse/util/constants.hpp"

#include <pthread.h>

#include <algorithm>
#include <new>
#include <system_error>
#include <thread>

namespace octofuse {

namespace {
thread_local bool in_worker = false;
ThreadPool* pool = nullptr;
}  // namespace

ThreadPool& ThreadPool::instance() {
  static ThreadPool* const made = [] {
    pool = new ThreadPool();
    // A forked child (Dask's process workers, multiprocessing) has only the forking thread:
    // it starts with an empty pool. The mutex is held across fork so the child's copy of
    // the pool's state is consistent.
    pthread_atfork([] { pool->mutex_.lock(); }, [] { pool->mutex_.unlock(); },
                   &ThreadPool::afterFork);
    return pool;
  }();
  return *made;
}

void ThreadPool::afterFork() {
  // the workers do not exist here: fresh synchronisation objects, no workers, no jobs
  new (&pool->mutex_) std::mutex();
  new (&pool->wake_) std::condition_variable();
  new (&pool->done_) std::condition_variable();
  new (&pool->queue_) std::deque<ParallelJob*>();
  pool->workers_ = 0;
}

std::size_t ThreadPool::size() {
  std::lock_guard lock(mutex_);
  return workers_;
}

void ThreadPool::grow(std::size_t workers) {
  workers = std::min<std::size_t>(workers, kMaxThreads - 1);
  while (workers_ < workers) {
    try {
      std::thread(&ThreadPool::workerLoop, this).detach();
    } catch (const std::system_error&) {
      return;  // the system's limit: fewer workers, the callers share the work
    } catch (const std::bad_alloc&) {
      return;
    }
    ++workers_;
  }
}

void ThreadPool::workerLoop() {
  in_worker = true;
  std::unique_lock lock(mutex_);
  for (;;) {
    wake_.wait(lock, [&] { return !queue_.empty(); });
    ParallelJob* job = queue_.front();
    if (--job->wanted == 0) queue_.pop_front();
    ++job->active;
    lock.unlock();
    job->run();
    lock.lock();
    if (--job->active == 0) done_.notify_all();
  }
}

void ThreadPool::run(ParallelJob& job, std::size_t helpers) {
  if (in_worker || helpers == 0) {  // nested: this worker runs every index
    job.run();
    return;
  }
  {
    std::lock_guard lock(mutex_);
    grow(helpers);
    job.wanted = std::min(helpers, workers_);
    if (job.wanted > 0) {
      queue_.push_back(&job);
      if (job.wanted == 1)
        wake_.notify_one();
      else
        wake_.notify_all();
    }
  }
  job.run();
  std::unique_lock lock(mutex_);
  if (job.wanted > 0) {  // workers busy elsewhere never took their places
    queue_.erase(std::find(queue_.begin(), queue_.end(), &job));
    job.wanted = 0;
  }
  done_.wait(lock, [&] { return job.active == 0; });
}

}  // namespace octofuse
