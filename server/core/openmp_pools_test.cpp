#include "server/core/openmp_pools.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <future>
#include <iterator>
#include <thread>

namespace mambabev::server {
namespace {

// Threads of this process now.
int ProcessThreads() {
  const std::filesystem::directory_iterator tasks("/proc/self/task");
  return static_cast<int>(std::distance(begin(tasks), end(tasks)));
}

// Waits up to 2 s for the process to have `expected` threads (helper threads exit
// asynchronously); returns the last count.
int WaitForThreads(int expected) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  int n = ProcessThreads();
  while (n != expected && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    n = ProcessThreads();
  }
  return n;
}

// A LibTorch reduction large enough to run as an OpenMP parallel region (of
// at::get_num_threads() threads).
float ParallelSum() { return torch::ones({1 << 22}).sum().item<float>(); }

TEST(RunOnExitingThreadTest, ReturnsTheResultOfAnotherThread) {
  const std::thread::id caller = std::this_thread::get_id();
  const std::thread::id ran_on = RunOnExitingThread([] { return std::this_thread::get_id(); });
  EXPECT_NE(ran_on, caller);
  EXPECT_EQ(RunOnExitingThread([] { return 41 + 1; }), 42);
}

TEST(RunOnExitingThreadTest, TheOpenMpPoolOfItsThreadEndsWithIt) {
  // Two threads per parallel region. Setting it starts LibTorch's own pthreadpool thread (for
  // QNNPACK, idle here), which stays: count from after it.
  at::set_num_threads(2);
  const int before = ProcessThreads();
  EXPECT_EQ(RunOnExitingThread(ParallelSum), static_cast<float>(1 << 22));
  EXPECT_EQ(WaitForThreads(before), before);

  // The same work on a thread that stays: its pool's helper thread stays too.
  std::promise<void> release;
  std::promise<float> sum;
  std::thread staying([&] {
    sum.set_value(ParallelSum());
    release.get_future().wait();
  });
  EXPECT_EQ(sum.get_future().get(), static_cast<float>(1 << 22));
  EXPECT_GE(ProcessThreads(), before + 2);  // the staying thread and at least one helper
  release.set_value();
  staying.join();
  EXPECT_EQ(WaitForThreads(before), before);
}

}  // namespace
}  // namespace mambabev::server
