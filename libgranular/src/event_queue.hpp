// granular — the event queue: grains ordered by the time of their pending
// event, ties broken by a rank per grain (a strict total order; the engine's
// tie rank, engine_core.hpp, which does not depend on the storage order, or
// the slot when no ranks are given). Two implementations with
// the same pop order: the indexed 4-ary heap the engine uses (EventHeap), and
// a calendar queue (CalendarQueue), whose instructions per update do not grow
// with the number of grains but which measured no faster in the engine at 1e5
// and 1e6 grains on the project's machine (three times the heap's memory per
// grain: more last-level misses at 1e5, and at 1e6 fewer instructions and
// misses that did not show in the timings; docs/performance.md). It is kept
// for the micro-benchmarks (bench/) and tested to pop in the heap's order.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "granular/large_pages.hpp"

namespace granular::detail {

// Indexed 4-ary min-heap of grains keyed by (time, rank): a strict total order
// (the ranks are a permutation of the slots; without them rank = slot), so the
// pop sequence does not depend on the heap's internal layout (which is what
// makes a restored checkpoint continue bit-identically) nor, with the engine's
// tie ranks, on the order the grains are stored in. The rank lives in the
// node's padding (16 bytes either way) and is fixed from build() to the next
// build(): update() keeps the node's rank. Four children
// per node halve the depth of a binary heap and keep siblings in one cache line.
//
// Times are stored as order-preserving 64-bit integers (ordered(): the sign
// bit flipped for positive values, every bit for negative ones; -0 folded into
// +0 first), so that a comparison of (time, id) is two integer compares that
// the compiler turns into flags and conditional moves: which of four children
// is least is data no branch predictor can guess. The order is the order of
// the doubles (NaN excluded: no time is NaN), so the pops are the same.
class EventHeap {
 public:
  struct Entry {
    double key;
    std::uint32_t id;
  };
  static constexpr std::uint32_t kArity = 4;
  // Largest heap whose sift_down picks children by selects (16-byte nodes:
  // 512 kB, half a typical L2 cache).
  static constexpr std::uint32_t kSelectMax = 1u << 15;

  // rank: one per key, a permutation of 0 .. n-1 (nullptr: rank = slot).
  void build(const std::vector<double>& keys, const std::uint32_t* rank = nullptr) {
    const auto n = static_cast<std::uint32_t>(keys.size());
    layout(n);
    pos_.resize(n);
    select_ = n <= kSelectMax;
    Node* const h = nodes();
    for (std::uint32_t i = 0; i < n; ++i) h[i] = {ordered(keys[i]), i, rank != nullptr ? rank[i] : i};
    for (std::int64_t k = n > 1 ? (static_cast<std::int64_t>(n) - 2) / kArity : -1; k >= 0; --k) {
      sift_down(static_cast<std::uint32_t>(k));
    }
    for (std::uint32_t k = 0; k < n; ++k) pos_[h[k].id] = k;
  }
  Entry top() const { return {unordered(nodes()[0].k), nodes()[0].id}; }
  bool empty() const { return (n_ == 0); }
  void update(std::uint32_t id, double key) {
    const std::uint32_t p = pos_[id];
    const std::uint64_t k = ordered(key);
    Node* const h = nodes();
    const std::uint64_t old = h[p].k;
    h[p].k = k;
    if (k < old) {
      sift_up(p);
    } else {
      sift_down(p);
    }
  }
  double key(std::uint32_t id) const { return unordered(nodes()[pos_[id]].k); }

  // The order-preserving integer image of a time and its inverse.
  static std::uint64_t ordered(double t) {
    const double z = t + 0.0;  // -0 -> +0 (equal as doubles, so one image)
    std::uint64_t b;
    std::memcpy(&b, &z, sizeof b);
    return (b >> 63) != 0 ? ~b : b | (std::uint64_t{1} << 63);
  }
  static double unordered(std::uint64_t k) {
    const std::uint64_t b = (k >> 63) != 0 ? k & ~(std::uint64_t{1} << 63) : ~k;
    double t;
    std::memcpy(&t, &b, sizeof t);
    return t;
  }

 private:
  struct Node {
    std::uint64_t k;
    std::uint32_t id, rank;
  };
  static_assert(sizeof(Node) == 16);
  static bool less(const Node& a, const Node& b) { return (a.k < b.k) | ((a.k == b.k) & (a.rank < b.rank)); }
  // (h: the nodes' base, read once: off_ could alias the pos_ stores.)
  void sift_up(std::uint32_t p) {
    Node* const h = nodes();
    const Node e = h[p];
    while (p > 0) {
      const std::uint32_t parent = (p - 1) / kArity;
      if (!less(e, h[parent])) break;
      h[p] = h[parent];
      pos_[h[p].id] = p;
      p = parent;
    }
    h[p] = e;
    pos_[e.id] = p;
  }
  void sift_down(std::uint32_t p) {
    const std::uint32_t n = n_;
    Node* const h = nodes();
    const Node e = h[p];
    for (;;) {
      const std::uint32_t first = kArity * p + 1;
      if (first >= n) break;
      std::uint32_t c;
      if (first + kArity <= n && select_) {
        // A full family: the least of four by index arithmetic on the
        // comparisons' outcomes (no branch on them). Only in heaps that fit
        // the cache: in larger ones the branches' speculation, which starts
        // loading the next family before the comparisons are known, is worth
        // more than the mispredictions (docs/performance.md).
        const std::uint32_t c01 = first + static_cast<std::uint32_t>(less(h[first + 1], h[first]));
        const std::uint32_t c23 = first + 2 + static_cast<std::uint32_t>(less(h[first + 3], h[first + 2]));
        const std::uint32_t w = static_cast<std::uint32_t>(less(h[c23], h[c01]));
        c = c01 + w * (c23 - c01);
      } else {
        c = first;
        const std::uint32_t last = std::min(first + kArity, n);
        for (std::uint32_t k = first + 1; k < last; ++k) {
          if (less(h[k], h[c])) c = k;
        }
      }
      if (!less(h[c], e)) break;
      h[p] = h[c];
      pos_[h[p].id] = p;
      p = c;
    }
    h[p] = e;
    pos_[e.id] = p;
  }
  // The nodes live in store_ from offset off_, chosen so that node 1 (and so
  // every family of four children, 4p + 1 .. 4p + 4) starts a 64-byte cache
  // line: a sift reads one line per level instead of two.
  void layout(std::uint32_t n) {
    store_.assign(std::size_t{n} + kArity, Node{});
    const auto addr = reinterpret_cast<std::uintptr_t>(store_.data() + 1);
    off_ = static_cast<std::uint32_t>(((64 - addr % 64) % 64) / sizeof(Node)) % kArity;
    n_ = n;
  }
  Node* nodes() { return store_.data() + off_; }
  const Node* nodes() const { return store_.data() + off_; }
  large_vector<Node> store_;
  std::uint32_t off_ = 0, n_ = 0;
  large_vector<std::uint32_t> pos_;
  bool select_ = true;
};

// A calendar queue (Brown 1988; the bucketed event queue of Marin & Cordero
// 1995 and DynamO) with exactly EventHeap's order: (time, id), ties by id.
//
// Time is cut into buckets of width w from an origin: bucket(t) =
// floor((t - origin) / w), computed as a rounded subtraction and product,
// both monotone, so bucket(t) never decreases as t grows and every event of
// bucket b precedes every event of bucket b + 1 in the total order. With cur
// the bucket the queue has reached:
// - near: a binary min-heap of the events with bucket <= cur, ordered by
//   (time, id): the earliest event of the queue is its top;
// - ring: B = 2^k singly linked lists, slot b mod B holding the events with
//   cur < bucket < cur + B, unordered (an insert is one link);
// - far: a binary min-heap of the events with bucket >= cur + B (and those at
//   infinity), moved into the ring as cur advances.
// An update does not look for the grain's earlier entry: it appends a new one
// and bumps the grain's version, so an entry whose version is no longer the
// grain's is stale and is dropped wherever it is met. When the near heap runs
// out, cur advances to the next non-empty slot and that slot's live entries
// are heapified. The width is chosen at build() from the keys so that a
// bucket holds about two events, the ring spans about four mean times
// between a grain's events, and every stale entry is dropped within a few
// such times (a full rebuild when entries exceed 4 per grain bounds memory).
class CalendarQueue {
 public:
  struct Entry {
    double key;
    std::uint32_t id;
  };

  void build(const std::vector<double>& keys) {
    const auto n = static_cast<std::uint32_t>(keys.size());
    live_.resize(n);
    for (std::uint32_t i = 0; i < n; ++i) live_[i] = {EventHeap::ordered(keys[i]), 0};
    rebuild(keys);
  }
  Entry top() {
    settle();
    return {EventHeap::unordered(near_.front().k), near_.front().id};
  }
  bool empty() const { return live_.empty(); }
  void update(std::uint32_t id, double key) {
    Live& l = live_[id];
    l.k = EventHeap::ordered(key);
    ++l.ver;
    place({l.k, id, l.ver}, bucket(key));
    if (++entries_ > limit_) compact();
  }
  double key(std::uint32_t id) const { return EventHeap::unordered(live_[id].k); }
  // Events per bucket the width aims at (the ring has at least two slots
  // per grain).
  static constexpr double kPerBucket = 2.0;

 private:
  struct Node {
    std::uint64_t k;
    std::uint32_t id, ver;
  };
  struct Link {
    Node n;
    std::uint32_t next;
  };
  struct Live {
    std::uint64_t k;
    std::uint32_t ver;
  };
  static constexpr std::uint32_t kNil = 0xffffffffu;
  static constexpr std::uint64_t kFar = std::uint64_t{1} << 62;  // bucket of +inf (and beyond 2^62 widths)
  // std::*_heap keep the greatest on top: "after" makes it the earliest.
  static bool after(const Node& a, const Node& b) { return a.k > b.k || (a.k == b.k && a.id > b.id); }
  bool stale(const Node& e) const { return live_[e.id].ver != e.ver; }

  std::uint64_t bucket(double t) const {
    const double x = (t - origin_) * inv_w_;
    if (!(x > 0.0)) return 0;  // before the origin (or NaN: none is)
    if (!(x < static_cast<double>(kFar))) return kFar;
    return static_cast<std::uint64_t>(x);
  }
  void place(const Node& e, std::uint64_t b) {
    if (b <= cur_) {
      near_.push_back(e);
      std::push_heap(near_.begin(), near_.end(), after);
    } else if (b - cur_ < slots_) {
      link(e, static_cast<std::uint32_t>(b & (slots_ - 1)));
    } else {
      far_.push_back(e);
      std::push_heap(far_.begin(), far_.end(), after);
    }
  }
  void link(const Node& e, std::uint32_t slot) {
    std::uint32_t p;
    if (free_ != kNil) {
      p = free_;
      free_ = pool_[p].next;
    } else {
      p = static_cast<std::uint32_t>(pool_.size());
      pool_.push_back({});
    }
    pool_[p] = {e, head_[slot]};
    head_[slot] = p;
    ++ringed_;
  }
  // Makes the near heap's top the earliest live event.
  void settle() {
    for (;;) {
      while (!near_.empty() && stale(near_.front())) {
        std::pop_heap(near_.begin(), near_.end(), after);
        near_.pop_back();
        --entries_;
      }
      if (!near_.empty()) return;
      advance();
    }
  }
  // Moves cur to the next bucket holding entries and loads it into near.
  void advance() {
    if (ringed_ == 0) {
      // Nothing in the ring: jump to the far heap's earliest live bucket.
      while (stale(far_.front())) pop_far();
      cur_ = bucket(EventHeap::unordered(far_.front().k));
    } else {
      do {
        ++cur_;
      } while (head_[cur_ & (slots_ - 1)] == kNil && !far_due());
    }
    // The far entries the window now reaches (the slot of cur among them).
    while (far_due()) {
      const Node e = far_.front();
      pop_far();
      if (stale(e)) continue;
      ++entries_;  // still in the queue, now in the ring or near
      place(e, bucket(EventHeap::unordered(e.k)));
    }
    const std::uint32_t slot = static_cast<std::uint32_t>(cur_ & (slots_ - 1));
    for (std::uint32_t p = head_[slot]; p != kNil;) {
      const Link& l = pool_[p];
      const std::uint32_t next = l.next;
      if (stale(l.n)) {
        --entries_;
      } else {
        near_.push_back(l.n);
      }
      pool_[p].next = free_;
      free_ = p;
      --ringed_;
      p = next;
    }
    head_[slot] = kNil;
    std::make_heap(near_.begin(), near_.end(), after);
  }
  bool far_due() const {
    if (far_.empty()) return false;
    const std::uint64_t b = bucket(EventHeap::unordered(far_.front().k));
    return b < cur_ + slots_;
  }
  void pop_far() {
    std::pop_heap(far_.begin(), far_.end(), after);
    far_.pop_back();
    --entries_;
  }
  // Drops every stale entry (a rebuild from the live keys).
  void compact() {
    std::vector<double> keys(live_.size());
    for (std::size_t i = 0; i < live_.size(); ++i) keys[i] = EventHeap::unordered(live_[i].k);
    rebuild(keys);
  }
  void rebuild(const std::vector<double>& keys) {
    const std::size_t n = keys.size();
    near_.clear();
    far_.clear();
    pool_.clear();
    free_ = kNil;
    ringed_ = 0;
    entries_ = n;
    limit_ = 4 * n + 1024;
    slots_ = 1024;
    while (slots_ < 2 * n) slots_ *= 2;
    head_.assign(slots_, kNil);
    choose_width(keys);
    cur_ = 0;
    pool_.reserve(n + n / 2);
    for (std::uint32_t i = 0; i < n; ++i) {
      const Live& l = live_[i];
      place({l.k, i, l.ver}, bucket(keys[i]));
    }
  }
  // origin = the earliest key; w = kPerBucket / (the keys' density at the
  // front), estimated from the earliest sixteenth of the finite keys.
  void choose_width(const std::vector<double>& keys) {
    std::vector<double> f;
    f.reserve(keys.size());
    for (double k : keys) {
      if (k < std::numeric_limits<double>::infinity()) f.push_back(k);
    }
    origin_ = f.empty() ? 0.0 : f[0];
    double w = 1.0;
    if (f.size() >= 2) {
      const std::size_t m = std::max<std::size_t>(1, f.size() / 16);  // < f.size()
      std::nth_element(f.begin(), f.begin() + static_cast<std::ptrdiff_t>(m), f.end());
      const double tm = f[m];
      const double t0 = *std::min_element(f.begin(), f.begin() + static_cast<std::ptrdiff_t>(m) + 1);
      origin_ = t0;
      if (tm > t0) {
        w = kPerBucket * (tm - t0) / static_cast<double>(m);
      } else {
        const double t1 = *std::max_element(f.begin(), f.end());
        if (t1 > t0) w = (t1 - t0) / static_cast<double>(f.size());
      }
    }
    inv_w_ = 1.0 / w;
    if (!(inv_w_ < std::numeric_limits<double>::infinity())) inv_w_ = 1.0;
  }

  std::vector<Live> live_;  // per grain: its key and the version of its live entry
  std::vector<Node> near_, far_;
  std::vector<Link> pool_;  // the ring's entries
  std::vector<std::uint32_t> head_;
  std::uint32_t free_ = kNil;   // free list through pool_[].next
  std::uint64_t slots_ = 1024;  // B, a power of two
  std::uint64_t cur_ = 0;
  std::size_t ringed_ = 0;  // entries in the ring
  std::size_t entries_ = 0, limit_ = 0;
  double origin_ = 0.0, inv_w_ = 1.0;
};

}  // namespace granular::detail
