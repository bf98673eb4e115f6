#include "flawforge/util/huge_pages.h"

#include <malloc.h>
#include <sys/mman.h>

#include <cstdlib>
#include <map>
#include <mutex>

#include "flawforge/util/error.h"

namespace flawforge {
namespace {

constexpr size_t kHugePage = size_t{2} << 20;
// Freed huge-page buffers kept for reuse (as malloc keeps its heap): up to
// this many bytes in all, and only buffers up to kMaxCachedBlock each.
constexpr size_t kMaxCachedBytes = size_t{256} << 20;
constexpr size_t kMaxCachedBlock = size_t{64} << 20;

size_t Rounded(size_t total) { return (total + kHugePage - 1) / kHugePage * kHugePage; }

class HugePageMatAllocator : public cv::MatAllocator {
 public:
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data0, size_t* step,
                         cv::AccessFlag /*flags*/, cv::UMatUsageFlags /*usage*/) const override {
    // Steps and total size as OpenCV's own allocator lays them out.
    size_t total = CV_ELEM_SIZE(type);
    for (int i = dims - 1; i >= 0; --i) {
      if (step != nullptr) {
        if (data0 != nullptr && step[i] != cv::Mat::AUTO_STEP) {
          total = step[i];
        } else {
          step[i] = total;
        }
      }
      total *= static_cast<size_t>(sizes[i]);
    }
    auto* u = new cv::UMatData(this);
    u->size = total;
    if (data0 != nullptr) {
      u->data = u->origdata = static_cast<uchar*>(data0);
      u->flags |= cv::UMatData::USER_ALLOCATED;
      return u;
    }
    uchar* data = nullptr;
    if (total >= kHugePage) {
      const size_t rounded = Rounded(total);
      data = TakeCached(rounded);
      if (data == nullptr) {
        data = static_cast<uchar*>(std::aligned_alloc(kHugePage, rounded));
        // Advice only: where the kernel declines, the memory is ordinary pages.
        if (data != nullptr) (void)madvise(data, rounded, MADV_HUGEPAGE);
      }
      if (data != nullptr) u->allocatorFlags_ = 1;  // a huge-page buffer
    }
    if (data == nullptr) data = static_cast<uchar*>(cv::fastMalloc(total));
    u->data = u->origdata = data;
    return u;
  }

  bool allocate(cv::UMatData* u, cv::AccessFlag /*flags*/,
                cv::UMatUsageFlags /*usage*/) const override {
    return u != nullptr;
  }

  void deallocate(cv::UMatData* u) const override {
    if (u == nullptr) return;
    FF_CHECK(u->urefcount == 0 && u->refcount == 0);
    if (!(u->flags & cv::UMatData::USER_ALLOCATED)) {
      if (u->allocatorFlags_ == 1) {
        GiveBack(u->origdata, Rounded(u->size));
      } else {
        cv::fastFree(u->origdata);
      }
      u->origdata = nullptr;
    }
    delete u;
  }

 private:
  // A cached buffer of exactly `rounded` bytes, or null.
  uchar* TakeCached(size_t rounded) const {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = cache_.find(rounded);
    if (it == cache_.end()) return nullptr;
    uchar* data = it->second;
    cache_.erase(it);
    cached_bytes_ -= rounded;
    return data;
  }

  // Keeps a freed buffer for reuse, or frees it when the cache is full.
  void GiveBack(uchar* data, size_t rounded) const {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (rounded <= kMaxCachedBlock && cached_bytes_ + rounded <= kMaxCachedBytes) {
        cache_.emplace(rounded, data);
        cached_bytes_ += rounded;
        return;
      }
    }
    std::free(data);
  }

  mutable std::mutex mu_;
  mutable std::multimap<size_t, uchar*> cache_;
  mutable size_t cached_bytes_ = 0;
};

}  // namespace

cv::MatAllocator* HugePageAllocator() {
  // Leaked on purpose: matrices may outlive every static destructor.
  static auto* const allocator = new HugePageMatAllocator();
  return allocator;
}

cv::Mat MakeHugePageMat(int rows, int cols, int type) {
  cv::Mat m;
  m.allocator = HugePageAllocator();
  m.create(rows, cols, type);
  return m;
}

void KeepFreedMemoryForReuse() {
  (void)mallopt(M_MMAP_THRESHOLD, 32 << 20);
  (void)mallopt(M_TRIM_THRESHOLD, 1 << 30);
}

}  // namespace flawforge
