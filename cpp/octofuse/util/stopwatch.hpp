// Per-stage times of an insertion (InsertStats' *_ms fields): a few steady_clock reads each.
#pragma once

#include <chrono>

namespace octofuse {

class Stopwatch {
 public:
  Stopwatch() : last_(std::chrono::steady_clock::now()) {}
  /// Milliseconds since the last lap (or the start); starts the next lap.
  double lap() {
    const auto now = std::chrono::steady_clock::now();
    const double ms = std::chrono::duration<double, std::milli>(now - last_).count();
    last_ = now;
    return ms;
  }

 private:
  std::chrono::steady_clock::time_point last_;
};

}  // namespace octofuse
