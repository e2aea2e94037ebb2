// The engine's allocator for large arrays (libgranular/include/granular/large_pages.hpp):
// arrays of at least 4 MB are 2 MB-aligned mappings advised MADV_HUGEPAGE
// (the kernel marks such a mapping "hg" in /proc/self/smaps), they hold,
// copy and grow like any vector, and small arrays come from the standard
// allocator. Whether the kernel then backs the advised range with huge pages
// depends on its settings and free memory; it is printed, not asserted.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "granular/large_pages.hpp"

namespace {

using granular::detail::large_vector;
using granular::detail::LargePages;

constexpr std::size_t kHuge = LargePages<double>::kHuge;

// The lines of /proc/self/smaps describing the mapping that holds p.
std::string smaps_entry(const void* p) {
  std::ifstream in("/proc/self/smaps");
  const auto a = reinterpret_cast<std::uintptr_t>(p);
  std::string line, entry;
  bool inside = false;
  while (std::getline(in, line)) {
    std::uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-') {  // a mapping's first line
      if (inside) break;
      inside = a >= lo && a < hi;
    }
    if (inside) entry += line + "\n";
  }
  return entry;
}

TEST(LargePages, LargeArraysAreHugePageAlignedAndAdvised) {
  if (!granular::detail::huge_pages_wanted()) GTEST_SKIP() << "GRANULAR_HUGE_PAGES=0 in the environment";
  large_vector<double> v(LargePages<double>::kMinBytes / sizeof(double) + 12345);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(v.data()) % kHuge, 0u);
  std::iota(v.begin(), v.end(), 0.0);
  const std::string entry = smaps_entry(v.data());
  ASSERT_FALSE(entry.empty()) << "no mapping in /proc/self/smaps holds the array";
  const auto flags = entry.find("VmFlags:");
  ASSERT_NE(flags, std::string::npos) << entry;
  // "hg": the mapping is advised MADV_HUGEPAGE (proc(5)).
  EXPECT_NE(entry.find(" hg", flags), std::string::npos) << entry;
  const auto huge = entry.find("AnonHugePages:");
  if (huge != std::string::npos) {
    std::cout << "[ info ] " << entry.substr(huge, entry.find('\n', huge) - huge) << " in the mapping of an array of "
              << v.size() * sizeof(double) / 1024 << " kB (rounded up to whole huge pages)\n";
  }
}

TEST(LargePages, LargeArraysHoldCopyAndGrowLikeVectors) {
  const std::size_t n = LargePages<std::uint32_t>::kMinBytes / sizeof(std::uint32_t) + 7;
  large_vector<std::uint32_t> v(n);
  std::iota(v.begin(), v.end(), 5u);
  const std::vector<std::uint32_t> plain(v.begin(), v.end());
  v.resize(3 * n);  // reallocates: a new mapping, the old one unmapped
  for (std::size_t k = 0; k < n; ++k) ASSERT_EQ(v[k], plain[k]) << k;
  for (std::size_t k = n; k < 3 * n; ++k) ASSERT_EQ(v[k], 0u) << k;
  large_vector<std::uint32_t> w;
  w.assign(plain.begin(), plain.end());
  EXPECT_TRUE(std::equal(w.begin(), w.end(), plain.begin(), plain.end()));
  v = w;  // copy assignment across sizes
  EXPECT_EQ(v.size(), n);
  EXPECT_EQ(v.back(), plain.back());
  v.clear();
  v.shrink_to_fit();
  EXPECT_EQ(v.capacity(), 0u);
}

TEST(LargePages, SmallArraysUseTheStandardAllocator) {
  large_vector<double> v(1000, 2.5);
  const std::string entry = smaps_entry(v.data());
  ASSERT_FALSE(entry.empty());
  // The standard allocator's heap: not a mapping of its own, never advised.
  EXPECT_EQ(entry.find(" hg", entry.find("VmFlags:")), std::string::npos) << entry;
  EXPECT_EQ(v[999], 2.5);
}

}  // namespace
