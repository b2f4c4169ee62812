#include "octofuse/util/key_box.hpp"

#include <cstdlib>
#include <new>

namespace octofuse {

void KeyBitmap::Free::operator()(std::uint64_t* p) const { std::free(p); }

KeyBitmap::KeyBitmap(const KeyBox& box)
    : box_(box),
      bits_(box.voxels()),
      // one word more: the vector trace's sink bit (bits_) for a lane that left the box
      words_(static_cast<std::size_t>(bits_ / 64 + 1)) {
  // calloc: a large box's pages are the kernel's zero pages until a ray touches them
  data_.reset(static_cast<std::uint64_t*>(std::calloc(words_, sizeof(std::uint64_t))));
  if (!data_) throw std::bad_alloc();
}

}  // namespace octofuse
