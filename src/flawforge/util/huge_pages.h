// An OpenCV allocator that backs large images with transparent huge pages.
//
// A fresh large cv::Mat is paid for by one page fault per 4 KiB the first time
// it is written; on virtual machines those faults can cost more than the work
// on the pixels (numpy avoids them the same way, madvise(MADV_HUGEPAGE)).
// Buffers of 2 MiB or more are aligned to 2 MiB and advised as huge-page
// memory; smaller ones come from cv::fastMalloc. Freed huge-page buffers (up
// to 64 MiB each, 256 MiB in all) are kept and handed out again for the same
// rounded size, as malloc reuses its heap, so repeated solves do not pay the
// faults (and the kernel's zeroing) again. New buffers are uninitialised
// either way, as any cv::Mat.
#pragma once

#include <opencv2/core.hpp>

namespace flawforge {

// The process-wide huge-page allocator (stateless, never destroyed).
cv::MatAllocator* HugePageAllocator();

// A new, uninitialised matrix from HugePageAllocator().
cv::Mat MakeHugePageMat(int rows, int cols, int type);
inline cv::Mat MakeHugePageMat(cv::Size size, int type) {
  return MakeHugePageMat(size.height, size.width, type);
}

}  // namespace flawforge
