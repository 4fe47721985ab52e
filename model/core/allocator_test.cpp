#include "model/core/allocator.h"

#include <gtest/gtest.h>

#include <cstdlib>

namespace mambabev {
namespace {

TEST(AllocatorTest, TheOperatorsEnvironmentWinsOverTheDefaultTuning) {
  ASSERT_EQ(setenv("MALLOC_MMAP_THRESHOLD_", "1048576", 1), 0);
  EXPECT_FALSE(KeepLargeAllocationsInHeap());
  ASSERT_EQ(unsetenv("MALLOC_MMAP_THRESHOLD_"), 0);
#if defined(__GLIBC__)
  EXPECT_TRUE(KeepLargeAllocationsInHeap());
#else
  EXPECT_FALSE(KeepLargeAllocationsInHeap());
#endif
}

}  // namespace
}  // namespace mambabev
