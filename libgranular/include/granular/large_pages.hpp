// granular — an allocator for large per-grain and per-cell arrays (the
// engine's, the estimators' raw sample) that asks the kernel for transparent huge pages.
//
// At N = 1e6 the event loop touches ~100 MB of records at random (a pair's
// partners, their pending events, the heap's nodes, the cell lists): with
// 4 kB pages nearly every such access misses the TLB and walks the page
// tables. Arrays of at least kMinBytes are mapped 2 MB-aligned and advised
// MADV_HUGEPAGE before their first touch, so the kernel backs them with 2 MB
// pages where it can (transparent huge pages in "madvise" mode, the Debian
// default, serve only advised memory). The advice changes where the bytes
// live, never their values: no trajectory changes. Smaller arrays (every
// shipped scene's) use the standard allocator. GRANULAR_HUGE_PAGES=0 in the
// environment turns the advice off (for measurements; docs/performance.md,
// "Huge pages at large N").
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <new>
#include <string_view>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace granular::detail {

// Whether large arrays are advised onto huge pages (read once from
// GRANULAR_HUGE_PAGES: "0" turns it off; anything else, or unset, on).
inline bool huge_pages_wanted() {
  static const bool on = [] {
    const char* v = std::getenv("GRANULAR_HUGE_PAGES");
    return v == nullptr || std::string_view(v) != "0";
  }();
  return on;
}

template <typename T>
struct LargePages {
  using value_type = T;
  static constexpr std::size_t kHuge = std::size_t{2} << 20;      // one huge page
  static constexpr std::size_t kMinBytes = std::size_t{4} << 20;  // smaller: the standard allocator

  LargePages() = default;
  template <typename U>
  explicit LargePages(const LargePages<U>& /*other*/) {}

  T* allocate(std::size_t n) {
    if (n > static_cast<std::size_t>(-1) / sizeof(T)) throw std::bad_array_new_length();
    const std::size_t bytes = n * sizeof(T);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= kMinBytes) {  // its own mapping whether advised or not: deallocate() needs only the size
      const std::size_t len = round_up(bytes);
      // Over-map by one huge page and trim to a 2 MB-aligned range of len bytes.
      void* raw = mmap(nullptr, len + kHuge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
      if (raw == MAP_FAILED) throw std::bad_alloc();
      auto* base = static_cast<char*>(raw);
      const std::size_t lead = (kHuge - reinterpret_cast<std::uintptr_t>(base) % kHuge) % kHuge;
      if (lead > 0) munmap(base, lead);
      if (kHuge - lead > 0) munmap(base + lead + len, kHuge - lead);
      if (huge_pages_wanted()) (void)madvise(base + lead, len, MADV_HUGEPAGE);  // advice only: on failure, 4 kB pages
      return reinterpret_cast<T*>(base + lead);
    }
#endif
    return std::allocator<T>{}.allocate(n);
  }
  void deallocate(T* p, std::size_t n) noexcept {
    const std::size_t bytes = n * sizeof(T);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= kMinBytes) {
      munmap(p, round_up(bytes));
      return;
    }
#endif
    std::allocator<T>{}.deallocate(p, n);
  }

  template <typename U>
  bool operator==(const LargePages<U>& /*other*/) const {
    return true;
  }

 private:
  static std::size_t round_up(std::size_t bytes) { return (bytes + kHuge - 1) / kHuge * kHuge; }
};

// A vector of the engine's state whose storage may be huge pages.
template <typename T>
using large_vector = std::vector<T, LargePages<T>>;

}  // namespace granular::detail
