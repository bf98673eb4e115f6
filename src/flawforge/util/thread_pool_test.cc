#include "flawforge/util/thread_pool.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

namespace flawforge {
namespace {

TEST(ThreadPool, ParallelForVisitsEveryIndexOnce) {
  ThreadPool pool(3);
  std::vector<std::atomic<int>> hits(1000);
  ParallelFor(pool, 0, 1000, [&](int64_t i) { hits[static_cast<size_t>(i)]++; });
  for (auto& h : hits) EXPECT_EQ(h.load(), 1);
}

TEST(ThreadPool, FirstExceptionIsRethrownAndStopsHandout) {
  ThreadPool pool(2);
  std::atomic<int> ran{0};
  // Indices after the failing one take 200 µs each, so that the other worker
  // cannot finish the whole range (20 s) while the first throw unwinds, even
  // on a loaded machine; without the pause it sometimes did.
  EXPECT_THROW(ParallelFor(pool, 0, 100000,
                           [&](int64_t i) {
                             ran++;
                             if (i == 10) throw std::runtime_error("boom");
                             if (i > 10)
                               std::this_thread::sleep_for(std::chrono::microseconds(200));
                           }),
               std::runtime_error);
  EXPECT_LT(ran.load(), 100000);
  // The pool is still usable.
  std::atomic<int> n{0};
  ParallelFor(pool, 0, 10, [&](int64_t) { n++; });
  EXPECT_EQ(n.load(), 10);
}

TEST(ThreadPool, EmptyRange) {
  ThreadPool pool(2);
  ParallelFor(pool, 5, 5, [](int64_t) { FAIL(); });
}

}  // namespace
}  // namespace flawforge
