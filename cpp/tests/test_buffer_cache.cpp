// The cache of large pixel buffers: alignment, reuse of freed buffers of the same size class,
// and its bounds.
#include "densevo/parallel/buffer_cache.hpp"
#include "densevo/image/image.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <vector>

using namespace densevo;

TEST(BufferCache, BuffersAreAlignedAndWritable) {
  for (std::size_t bytes : {std::size_t{1}, std::size_t{100}, kMinCachedBytes - 1, kMinCachedBytes,
                            std::size_t{1} << 20, (std::size_t{5} << 20) + 7}) {
    void* p = allocateBuffer(bytes);
    ASSERT_NE(p, nullptr);
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % kBufferAlignment, 0u) << bytes;
    std::memset(p, 0xab, bytes);
    releaseBuffer(p);
  }
  releaseBuffer(nullptr);
}

TEST(BufferCache, AFreedBufferIsHandedOutAgainForTheSameSizeClass) {
  if (!bufferCacheEnabled()) GTEST_SKIP() << "built without the buffer cache (AddressSanitizer)";
  releaseCachedBuffers();
  const std::size_t bytes = 640 * 480 * sizeof(float);
  void* a = allocateBuffer(bytes);
  releaseBuffer(a);
  EXPECT_GE(cachedBufferBytes(), bytes);
  // A request a few percent smaller (the reference points of the next frame) is in the same
  // class and gets the same memory back.
  void* b = allocateBuffer(bytes - bytes / 50);
  EXPECT_EQ(a, b);
  EXPECT_EQ(cachedBufferBytes(), 0u);
  // One twice as large is not served from a smaller block.
  releaseBuffer(b);
  void* c = allocateBuffer(2 * bytes);
  EXPECT_NE(c, b);
  releaseBuffer(c);
  releaseCachedBuffers();
  EXPECT_EQ(cachedBufferBytes(), 0u);
}

TEST(BufferCache, TheCacheStaysWithinItsBounds) {
  if (!bufferCacheEnabled()) GTEST_SKIP() << "built without the buffer cache (AddressSanitizer)";
  releaseCachedBuffers();
  // Many distinct sizes, none asked for again: the oldest are released.
  std::vector<void*> held;
  for (std::size_t k = 0; k < 3 * kMaxCachedBlocks; ++k) held.push_back(allocateBuffer(kMinCachedBytes * (k + 1)));
  for (void* p : held) releaseBuffer(p);
  EXPECT_LE(cachedBufferBytes(), kMaxCachedBytes);
  releaseCachedBuffers();
}

TEST(BufferCache, ImagesMadeOneAfterAnotherReuseTheirMemory) {
  if (!bufferCacheEnabled()) GTEST_SKIP() << "built without the buffer cache (AddressSanitizer)";
  releaseCachedBuffers();
  const float* first = nullptr;
  for (int i = 0; i < 5; ++i) {
    Image<float> img(640, 480, static_cast<float>(i));
    EXPECT_EQ(img(639, 479), static_cast<float>(i));
    if (i == 0) first = img.data();
    else EXPECT_EQ(img.data(), first) << "frame " << i;
  }
  releaseCachedBuffers();
}

TEST(BufferCache, LimitsDefaultToTheDocumentedValues) {
  const BufferCacheLimits defaults;
  EXPECT_EQ(defaults.max_bytes, kMaxCachedBytes);
  EXPECT_EQ(defaults.max_blocks, kMaxCachedBlocks);
  EXPECT_EQ(bufferCacheLimits().max_bytes, kMaxCachedBytes);
  EXPECT_EQ(bufferCacheLimits().max_blocks, kMaxCachedBlocks);
}

TEST(BufferCache, SetLimitsBoundTheCacheAndEvictAtOnce) {
  if (!bufferCacheEnabled()) GTEST_SKIP() << "built without the buffer cache (AddressSanitizer)";
  const BufferCacheLimits saved = bufferCacheLimits();
  releaseCachedBuffers();
  // Ten buffers of distinct classes, all freed: all kept under the default limits.
  std::vector<void*> held;
  for (std::size_t k = 0; k < 10; ++k) held.push_back(allocateBuffer((std::size_t{64} << 10) * (k + 1)));
  for (void* p : held) releaseBuffer(p);
  const std::size_t all = cachedBufferBytes();
  EXPECT_GT(all, std::size_t{10} * (64 << 10));
  // At most three blocks: the seven oldest go at once.
  setBufferCacheLimits({kMaxCachedBytes, 3});
  EXPECT_EQ(bufferCacheLimits().max_blocks, 3u);
  EXPECT_LT(cachedBufferBytes(), all);
  EXPECT_LE(cachedBufferBytes(), std::size_t{3} * (800 << 10));
  // Byte limit of 1 MiB: a freed 2 MiB buffer is not kept, and the kept ones fit in 1 MiB.
  setBufferCacheLimits({std::size_t{1} << 20, kMaxCachedBlocks});
  EXPECT_LE(cachedBufferBytes(), std::size_t{1} << 20);
  void* big = allocateBuffer(std::size_t{2} << 20);
  releaseBuffer(big);
  EXPECT_LE(cachedBufferBytes(), std::size_t{1} << 20);
  // Nothing cached: a freed buffer is returned to the system, and the next one of the same
  // class is not the same memory from the cache (the byte count stays 0).
  setBufferCacheLimits({0, kMaxCachedBlocks});
  EXPECT_EQ(cachedBufferBytes(), 0u);
  void* a = allocateBuffer(std::size_t{1} << 20);
  releaseBuffer(a);
  EXPECT_EQ(cachedBufferBytes(), 0u);
  setBufferCacheLimits(saved);
  releaseCachedBuffers();
}
