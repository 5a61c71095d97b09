// The runtime's CPU memory tuning: the caching allocator reuses a freed activation block of the
// same size (no new mapping, so no page faults in the next step) and keeps small ones out.
#include "core/runtime.hpp"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace airtrack {
namespace {

TEST(CachingAllocator, ReusesLargeBlocksOfTheSameSize) {
  configure_allocator();
  void* first = nullptr;
  {
    torch::Tensor a = torch::empty({1 << 20}, torch::kFloat);  // 4 MiB
    first = a.data_ptr();
    a.fill_(3);
  }
  torch::Tensor b = torch::empty({1 << 20}, torch::kFloat);
  EXPECT_EQ(b.data_ptr(), first);  // the cached block, not a new one
  torch::Tensor c = torch::empty({1 << 20}, torch::kFloat);
  EXPECT_NE(c.data_ptr(), first);  // in use: a second block
  b.fill_(1);
  c.fill_(2);
  EXPECT_EQ(b.sum().item<float>(), float(1 << 20));
  EXPECT_EQ(c.sum().item<float>(), float(2 << 20));
  // A block of another size is not handed out for this one (sizes round to 64 KiB).
  torch::Tensor d = torch::empty({(1 << 20) + (1 << 15)}, torch::kFloat);
  EXPECT_NE(d.data_ptr(), first);
}

TEST(CachingAllocator, TensorsStayUsableThroughOps) {
  configure_allocator();
  torch::manual_seed(0);
  const torch::Tensor x = torch::randn({8, 16, 64, 64});
  const torch::Tensor w = torch::randn({16, 16, 3, 3});
  const torch::Tensor y1 = torch::conv2d(x, w, {}, 1, 1);
  const torch::Tensor y2 = torch::conv2d(x, w, {}, 1, 1);
  EXPECT_TRUE(torch::equal(y1, y2));
}

TEST(MallocDecay, WithoutJemallocNothingChanges) {
  // The test binaries run on glibc's malloc (only the command and the benchmarks link
  // jemalloc): no mallctl, so the call reports false and touches nothing.
  EXPECT_FALSE(return_idle_malloc_pages(5000));
  EXPECT_FALSE(return_idle_malloc_pages(0));
}

}  // namespace
}  // namespace airtrack
