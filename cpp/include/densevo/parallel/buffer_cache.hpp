/// @file buffer_cache.hpp
/// Recycling of the large pixel buffers of frames.
///
/// Every frame allocates the same dozen or so buffers (images, pyramid levels, gradients,
/// reference points), about 10 MB at 640x480, and frees them a frame or two later. Left to
/// malloc, buffers that large are mapped afresh and their pages faulted in on first touch
/// (hundreds of page faults per frame), and the heap's resident size moves in steps of a
/// whole buffer as malloc switches between mapping and reusing them. Buffers of at least
/// kMinCachedBytes are therefore pages mapped for them alone, in size classes an eighth of a
/// power of two apart; freed ones are kept in a small process-wide cache (the oldest are
/// unmapped beyond the limits of BufferCacheLimits) and handed out again for requests of the
/// same class: in a running tracker the resident size stays flat and no pages are faulted in.
/// Under AddressSanitizer nothing is cached, so that use after free stays detectable.
///
/// The limits are a policy of the process, not of one frame: setBufferCacheLimits changes
/// them (a host short of memory can set max_bytes = 0 to cache nothing; the default keeps
/// about two frames of 640x480 buffers).
#pragma once

#include <cstddef>

namespace densevo {

/// Buffers smaller than this are not cached (malloc recycles them well).
constexpr std::size_t kMinCachedBytes = std::size_t{8} << 10;
/// Default of BufferCacheLimits::max_bytes: at most this many bytes of free buffers are kept,
constexpr std::size_t kMaxCachedBytes = std::size_t{64} << 20;
/// Default of BufferCacheLimits::max_blocks: and at most this many buffers (about two frames'
/// worth).
constexpr std::size_t kMaxCachedBlocks = 128;
/// Alignment of every buffer (a cache line; enough for any SIMD load).
constexpr std::size_t kBufferAlignment = 64;

/// Uninitialised memory for `bytes` bytes, aligned to kBufferAlignment. Throws std::bad_alloc.
void* allocateBuffer(std::size_t bytes);
/// Returns a buffer of allocateBuffer (nullptr is ignored).
void releaseBuffer(void* p) noexcept;
/// Bytes held by free buffers in the cache.
std::size_t cachedBufferBytes() noexcept;
/// Frees every buffer in the cache.
void releaseCachedBuffers() noexcept;
/// False when built without the cache (AddressSanitizer).
bool bufferCacheEnabled() noexcept;

/// Bounds on the free buffers the cache keeps. A buffer freed when keeping it would exceed
/// either bound makes the oldest free buffers go first; a buffer larger than max_bytes is
/// never kept.
struct BufferCacheLimits {
  std::size_t max_bytes = kMaxCachedBytes;    ///< bytes of free buffers kept (0: cache nothing)
  std::size_t max_blocks = kMaxCachedBlocks;  ///< number of free buffers kept (0: cache nothing)
};
/// Sets the limits of the process-wide cache (thread-safe) and frees the cached buffers beyond
/// them at once. Defaults: kMaxCachedBytes (64 MiB), kMaxCachedBlocks (128).
void setBufferCacheLimits(const BufferCacheLimits& limits) noexcept;
/// The limits in force.
BufferCacheLimits bufferCacheLimits() noexcept;

}  // namespace densevo
