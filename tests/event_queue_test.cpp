// The event queues (libgranular/src/event_queue.hpp): the calendar queue
// pops the same (time, id) sequence as the engine's 4-ary heap under the
// event loop's traffic, ties and infinities included, so it could replace the
// heap without changing a trajectory. The reference is EventHeap itself, an independent
// implementation of the same total order (checked here against a sort).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <random>
#include <utility>
#include <vector>

#include "event_queue.hpp"

namespace {

using granular::detail::CalendarQueue;
using granular::detail::EventHeap;

constexpr double kInf = std::numeric_limits<double>::infinity();

CalendarQueue calendar_queue(const std::vector<double>& keys) {
  CalendarQueue q;
  q.build(keys);
  return q;
}

// Times on a coarse grid (many exact ties) or drawn freely, sometimes +inf.
double draw_delay(std::mt19937_64& rng, int mode) {
  std::exponential_distribution<double> e(1.0);
  std::uniform_int_distribution<int> grid(0, 7);
  if (mode == 0) return e(rng);
  if (mode == 1) return 0.25 * grid(rng);  // exact ties, zero delays included
  return std::uniform_int_distribution<int>(0, 20)(rng) == 0 ? kInf : e(rng);
}

// Replays `steps` rounds of the event loop's traffic on the heap and on the
// calendar queue: pop the earliest, give it a new key at or after it, move
// one random other grain (rarely to before the current time, or to +inf), and
// sometimes rebuild from the current keys (a re-synchronisation). Every top
// must agree.
void same_pops(std::uint32_t n, int mode, int steps, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<double> keys(n);
  for (auto& k : keys) k = draw_delay(rng, mode) * n * 0.01;
  EventHeap heap;
  heap.build(keys);
  CalendarQueue cal = calendar_queue(keys);
  std::uniform_int_distribution<std::uint32_t> pick(0, n - 1);
  std::uniform_int_distribution<int> rare(0, 999);
  for (int s = 0; s < steps; ++s) {
    const auto a = heap.top();
    const auto b = cal.top();
    ASSERT_EQ(a.id, b.id) << "step " << s;
    ASSERT_EQ(a.key, b.key) << "step " << s;
    if (a.key == kInf) break;  // nothing left to happen
    const double t = a.key;
    const double k1 = t + draw_delay(rng, mode);
    heap.update(a.id, k1);
    cal.update(a.id, k1);
    const std::uint32_t j = pick(rng);
    const double k2 = rare(rng) == 0 ? t - 0.5 : t + draw_delay(rng, mode);
    heap.update(j, k2);
    cal.update(j, k2);
    ASSERT_EQ(heap.key(j), cal.key(j));
    if (rare(rng) < 2) {  // a rebuild from the keys as they are
      for (std::uint32_t i = 0; i < n; ++i) keys[i] = heap.key(i);
      heap.build(keys);
      cal.build(keys);
    }
  }
}

TEST(EventQueue, HeapPopsInSortedOrder) {
  std::mt19937_64 rng(3);
  const std::uint32_t n = 5000;
  std::vector<double> keys(n);
  for (auto& k : keys) k = draw_delay(rng, 1);
  std::vector<std::pair<double, std::uint32_t>> want;
  for (std::uint32_t i = 0; i < n; ++i) want.emplace_back(keys[i], i);
  std::sort(want.begin(), want.end());
  EventHeap heap;
  heap.build(keys);
  for (std::uint32_t k = 0; k < n; ++k) {
    const auto e = heap.top();
    ASSERT_EQ(e.key, want[k].first);
    ASSERT_EQ(e.id, want[k].second);
    heap.update(e.id, kInf);
  }
}

TEST(EventQueue, CalendarPopsLikeTheHeapFreeTimes) { same_pops(20000, 0, 300000, 1); }

TEST(EventQueue, CalendarPopsLikeTheHeapWithTies) { same_pops(3000, 1, 200000, 2); }

TEST(EventQueue, CalendarPopsLikeTheHeapWithInfinities) { same_pops(3000, 2, 200000, 3); }

TEST(EventQueue, CalendarSmallAndDegenerate) {
  same_pops(1, 0, 1000, 4);
  same_pops(2, 1, 1000, 5);
  // Every key equal, then every key infinite.
  for (double k : {1.5, kInf}) {
    std::vector<double> keys(100, k);
    EventHeap heap;
    heap.build(keys);
    CalendarQueue cal = calendar_queue(keys);
    for (int s = 0; s < 100; ++s) {
      const auto a = heap.top();
      const auto b = cal.top();
      ASSERT_EQ(a.id, b.id);
      ASSERT_EQ(a.key, b.key);
      heap.update(a.id, a.key + s);
      cal.update(a.id, a.key + s);
    }
  }
}

// Many updates of grains that never come due (no pop in between): the queue
// compacts its stale entries instead of growing without bound, and still
// agrees with the heap.
TEST(EventQueue, CalendarCompactsStaleEntries) {
  const std::uint32_t n = 500;
  std::vector<double> keys(n);
  for (std::uint32_t i = 0; i < n; ++i) keys[i] = 1.0 + i;
  EventHeap heap;
  heap.build(keys);
  CalendarQueue cal = calendar_queue(keys);
  std::mt19937_64 rng(6);
  std::uniform_real_distribution<double> later(1000.0, 2000.0);
  for (int s = 0; s < 50000; ++s) {
    const std::uint32_t j = 1 + static_cast<std::uint32_t>(s % (n - 1));
    const double k = later(rng);
    heap.update(j, k);
    cal.update(j, k);
  }
  for (std::uint32_t s = 0; s < n; ++s) {
    const auto a = heap.top();
    const auto b = cal.top();
    ASSERT_EQ(a.id, b.id);
    ASSERT_EQ(a.key, b.key);
    heap.update(a.id, kInf);
    cal.update(a.id, kInf);
  }
}

}  // namespace
