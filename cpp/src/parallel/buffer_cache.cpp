#include "densevo/parallel/buffer_cache.hpp"

#include <cstdint>
#include <deque>
#include <mutex>
#include <new>

#if defined(__unix__) || defined(__APPLE__)
#include <pthread.h>
#include <sys/mman.h>
#define DENSEVO_BUFFER_MMAP 1
#endif

#if defined(__SANITIZE_ADDRESS__)
#define DENSEVO_NO_BUFFER_CACHE 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define DENSEVO_NO_BUFFER_CACHE 1
#endif
#endif

namespace densevo {
namespace {

// Each block starts with a header of one alignment unit holding its capacity (whole block,
// header included); the caller gets the memory after it.
constexpr std::size_t kHeader = kBufferAlignment;
constexpr std::size_t kPage = 4096;

struct Block {
  std::size_t capacity;
  void* base;
};

struct Cache {
  std::mutex m;
  std::deque<Block> free;  // oldest first
  std::size_t bytes = 0;
  BufferCacheLimits limits;
};

/// Never destroyed: frames may be freed during static destruction, after any cache object
/// would be gone. Cached blocks stay reachable through it. Its mutex is held across fork()
/// (pthread_atfork), so that a child forked while another thread was inside the cache does
/// not find the mutex locked by a thread it does not have.
Cache& cache() {
  static Cache* c = [] {
    Cache* made = new Cache;
#if DENSEVO_BUFFER_MMAP
    pthread_atfork([] { cache().m.lock(); }, [] { cache().m.unlock(); }, [] { cache().m.unlock(); });
#endif
    return made;
  }();
  return *c;
}

/// Size class of a cached block: the request rounded up to an eighth of its power of two,
/// then to whole pages, so that requests that differ by a few percent (the reference points
/// of consecutive frames) share a class. Waste at most 12.5 % plus a page.
std::size_t sizeClass(std::size_t need) {
  std::size_t top = kMinCachedBytes;
  while (top * 2 <= need) top *= 2;
  const std::size_t step = top / 8;
  const std::size_t c = (need + step - 1) / step * step;
  return (c + kPage - 1) / kPage * kPage;
}

// Cached blocks are mapped pages of their own: their memory goes back to the system when they
// are evicted, and they never fragment malloc's heap.
void* rawAllocate(std::size_t capacity, bool large) {
#ifdef DENSEVO_BUFFER_MMAP
  if (large) {
    void* p = ::mmap(nullptr, capacity, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw std::bad_alloc();
    return p;
  }
#endif
  (void)large;
  return ::operator new(capacity, std::align_val_t(kBufferAlignment));
}

void rawFree(void* base, std::size_t capacity, bool large) noexcept {
#ifdef DENSEVO_BUFFER_MMAP
  if (large) {
    ::munmap(base, capacity);
    return;
  }
#endif
  (void)capacity;
  (void)large;
  ::operator delete(base, std::align_val_t(kBufferAlignment));
}

/// Unmaps the oldest free blocks until the cache is within its limits. Caller holds c.m.
void evictBeyondLimits(Cache& c) noexcept {
  while (!c.free.empty() && (c.bytes > c.limits.max_bytes || c.free.size() > c.limits.max_blocks)) {
    c.bytes -= c.free.front().capacity;
    rawFree(c.free.front().base, c.free.front().capacity, true);
    c.free.pop_front();
  }
}

void* hand(void* base, std::size_t capacity) {
  *static_cast<std::size_t*>(base) = capacity;
  return static_cast<std::uint8_t*>(base) + kHeader;
}

}  // namespace

void* allocateBuffer(std::size_t bytes) {
  if (bytes > static_cast<std::size_t>(-1) / 4) throw std::bad_alloc();
  const std::size_t need = bytes + kHeader;
  const bool large = need >= kMinCachedBytes;
  const std::size_t capacity = large ? sizeClass(need) : need;
#ifndef DENSEVO_NO_BUFFER_CACHE
  if (large) {
    Cache& c = cache();
    std::lock_guard<std::mutex> lock(c.m);
    for (std::size_t i = c.free.size(); i-- > 0;) {  // the most recently freed first
      if (c.free[i].capacity != capacity) continue;
      const Block b = c.free[i];
      c.free.erase(c.free.begin() + static_cast<std::ptrdiff_t>(i));
      c.bytes -= b.capacity;
      return hand(b.base, b.capacity);
    }
  }
#endif
  return hand(rawAllocate(capacity, large), capacity);
}

void releaseBuffer(void* p) noexcept {
  if (!p) return;
  void* base = static_cast<std::uint8_t*>(p) - kHeader;
  const std::size_t capacity = *static_cast<std::size_t*>(base);
  const bool large = capacity >= kMinCachedBytes;
#ifndef DENSEVO_NO_BUFFER_CACHE
  if (large) {
    Cache& c = cache();
    std::lock_guard<std::mutex> lock(c.m);
    if (capacity <= c.limits.max_bytes && c.limits.max_blocks > 0) {
      try {
        c.free.push_back({capacity, base});
      } catch (...) {
        rawFree(base, capacity, large);  // no memory for the bookkeeping: do not cache
        return;
      }
      c.bytes += capacity;
      // Blocks nobody asked for again within the last max_blocks releases go.
      evictBeyondLimits(c);
      return;
    }
  }
#endif
  rawFree(base, capacity, large);
}

std::size_t cachedBufferBytes() noexcept {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.m);
  return c.bytes;
}

void releaseCachedBuffers() noexcept {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.m);
  for (const Block& b : c.free) rawFree(b.base, b.capacity, true);
  c.free.clear();
  c.bytes = 0;
}

void setBufferCacheLimits(const BufferCacheLimits& limits) noexcept {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.m);
  c.limits = limits;
  evictBeyondLimits(c);
}

BufferCacheLimits bufferCacheLimits() noexcept {
  Cache& c = cache();
  std::lock_guard<std::mutex> lock(c.m);
  return c.limits;
}

bool bufferCacheEnabled() noexcept {
#ifdef DENSEVO_NO_BUFFER_CACHE
  return false;
#else
  return true;
#endif
}

}  // namespace densevo
