// A fixed-size thread pool and a parallel-for over an index range.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <mutex>
#include <queue>
#include <thread>
#include <vector>

namespace flawforge {

// Number of hardware threads (at least 1).
int HardwareThreads();

class ThreadPool {
 public:
  // num_threads <= 0 means HardwareThreads().
  explicit ThreadPool(int num_threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(workers_.size()); }
  // Queues a task. Tasks must not throw; wrap them (ParallelFor does).
  void Submit(std::function<void()> task);
  // Blocks until every submitted task has finished.
  void Wait();

 private:
  void WorkerLoop();

  std::vector<std::thread> workers_;
  std::queue<std::function<void()>> tasks_;
  std::mutex mu_;
  std::condition_variable has_task_, all_done_;
  int64_t pending_ = 0;
  bool stop_ = false;
};

// Calls body(i) for i in [begin, end) on the pool's threads, handing out indices
// dynamically. The first exception thrown by a body stops the hand-out of new
// indices and is rethrown here once running bodies have finished.
void ParallelFor(ThreadPool& pool, int64_t begin, int64_t end,
                 const std::function<void(int64_t)>& body);

}  // namespace flawforge
