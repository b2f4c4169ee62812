// Scratch memory. LargeArray: a large scratch array of plain data, default-constructed (not zeroed): its pages are asked for as
// transparent huge pages where the kernel offers them (madvise), so filling tens of MB costs
// a few page faults instead of thousands. Internal to the core.
#pragma once

#include <sys/mman.h>

#include <cstddef>
#include <cstdlib>
#include <memory>
#include <new>
#include <type_traits>
#include <vector>

namespace octofuse {

template <typename T>
class LargeArray {
  static_assert(std::is_trivially_destructible_v<T>, "LargeArray holds plain data");

 public:
  explicit LargeArray(std::size_t n) : n_(n) {
    constexpr std::size_t kHuge = std::size_t{2} << 20;
    const std::size_t bytes = n * sizeof(T);
    if (bytes >= kHuge) {
      const std::size_t rounded = (bytes + kHuge - 1) / kHuge * kHuge;
      data_.reset(static_cast<T*>(std::aligned_alloc(kHuge, rounded)));
      if (data_) madvise(data_.get(), rounded, MADV_HUGEPAGE);  // a hint: may be refused
    } else {
      data_.reset(static_cast<T*>(std::malloc(bytes > 0 ? bytes : 1)));
    }
    if (!data_) throw std::bad_alloc();
    std::uninitialized_default_construct_n(data_.get(), n);  // (no stores for plain data)
  }
  std::size_t size() const { return n_; }
  T* data() { return data_.get(); }
  const T* data() const { return data_.get(); }
  T& operator[](std::size_t i) { return data_[i]; }
  const T& operator[](std::size_t i) const { return data_[i]; }

 private:
  struct Free {
    void operator()(T* p) const { std::free(p); }
  };
  std::size_t n_;
  std::unique_ptr<T[], Free> data_;
};

/// Scratch vectors a thread keeps between calls (their pages stay touched), released when a
/// call leaves them holding more than `max_elements`: the guard of one call.
template <typename T>
struct KeptScratch {
  std::vector<std::vector<T>>& vectors;
  std::size_t max_elements;
  ~KeptScratch() {
    std::size_t kept = 0;
    for (const auto& v : vectors) kept += v.capacity();
    if (kept > max_elements) std::vector<std::vector<T>>().swap(vectors);
  }
};

}  // namespace octofuse
