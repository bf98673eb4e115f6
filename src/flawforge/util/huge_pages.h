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

// Asks glibc's malloc to keep freed memory for reuse: blocks up to 32 MiB
// come from its heap instead of fresh mappings (M_MMAP_THRESHOLD), and the
// heap is not handed back to the kernel while less than 1 GiB of it is free
// (M_TRIM_THRESHOLD). libtorch allocates every activation and gradient of a
// training step anew and frees them after it; with glibc's defaults the
// large ones are mapped and unmapped each step, and every 4 KiB of them is a
// page fault on first touch, which on virtual machines cost more than the
// arithmetic: train-generator's step at 128 px went from 0.47 to 1.12 steps/s
// (bench/compare_diffusion.sh). The process's resident memory stays at its
// high-water mark. Called once by the flawforge executable and the benches
// that time it.
void KeepFreedMemoryForReuse();

}  // namespace flawforge
