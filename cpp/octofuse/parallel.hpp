// Running a few workers on threads without ever calling std::terminate.
#pragma once

#include <cstddef>
#include <exception>
#include <system_error>
#include <thread>
#include <vector>

namespace octofuse {

/// Calls work(t) for t = 0..n-1: work(0) on the calling thread, the others on new threads.
/// A thread that cannot be started (std::system_error: the system's thread or memory
/// limits) is not an error: its index runs on the calling thread instead, so callers whose
/// workers share a work queue, or own fixed parts of the input, get the same result. Every
/// started thread is joined before returning; an exception thrown by any work(t) is
/// rethrown here afterwards (the first by index).
template <typename Work>
void runParallel(std::size_t n, Work&& work) {
  if (n == 0) return;
  std::vector<std::exception_ptr> errors(n);
  auto guarded = [&](std::size_t t) noexcept {
    try {
      work(t);
    } catch (...) {
      errors[t] = std::current_exception();
    }
  };
  std::vector<std::thread> pool;
  std::size_t started = 1;
  try {
    pool.reserve(n - 1);
    for (; started < n; ++started) pool.emplace_back(guarded, started);
  } catch (const std::system_error&) {
    // fewer threads: the rest runs here
  } catch (const std::bad_alloc&) {
  }
  guarded(0);
  for (std::size_t t = started; t < n; ++t) guarded(t);
  for (auto& th : pool) th.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
}

}  // namespace octofuse
