// granular — the stream reader's private state (StreamReader::Impl) and the
// pieces its two parts share: the reader proper (stream_reader.cpp: open,
// checks, chunk decoding, read, verify) and replay (stream_replay.cpp).
#pragma once

#include <hdf5.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "granular/stream.hpp"
#include "stream_format.hpp"

namespace granular::detail::stream {

[[noreturn]] inline void fail(const std::string& where, const std::string& what) {
  throw StreamError(where + ": " + what);
}

inline std::string fmt_rows(std::uint64_t a, std::uint64_t b) {  // rows [a, b)
  std::ostringstream os;
  os << "rows " << a << ".." << (b > a ? b - 1 : a);
  return os.str();
}

inline std::string fmt_time(double t) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", t);
  return buf;
}

inline const char* kind_name(std::uint8_t k) {
  switch (k) {
    case 0:
      return "pair";
    case 1:
      return "wall";
    case 2:
      return "sieve";
    case 3:
      return "injection";
    case 4:
      return "rest change";
    default:
      return "unknown kind";
  }
}

// Thrown inside a replay to stop it at a bad row when up_to_last_valid is set.
struct StopAt {
  std::uint64_t row;
  std::string why;
};

// One block of rows as read from the file (float32 widened to double).
struct Block {
  std::uint64_t first = 0, count = 0;
  std::vector<double> time;
  std::vector<std::uint8_t> kind, wall, outcome;
  std::vector<std::uint32_t> i, j;
  std::vector<Vec2> vec[kNumCols];
  std::vector<double> real[kNumCols];
};

// Each grain's last known (time, position, velocity), extrapolated to sample
// times as the engine does (EngineCore::extrapolate).
class Tracker {
 public:
  void init(const Scene& scene, const Snapshot& s) {
    g_ = scene.gravity;
    periodic_ = scene.domain == DomainKind::kPeriodic;
    W_ = scene.width;
    H_ = scene.height;
    x0_ = -0.5 * scene.width;
    const std::size_t n = s.r.size();
    t_.assign(n, s.time);
    r_ = s.r;
    v_ = s.v;
    asleep_.assign(s.asleep.begin(), s.asleep.end());
    radius_ = s.radius;
    mass_ = s.mass;
    sr_.resize(n);
    sv_.resize(n);
    collisions_ = s.collisions;
  }
  void set(std::uint32_t id, double t, Vec2 r, Vec2 v) {
    t_[id] = t;
    r_[id] = r;
    v_[id] = v;
  }
  void set_radius(std::uint32_t id, double radius) { radius_[id] = radius; }
  // A grain falling asleep (fixed at its position, no gravity) or waking.
  void set_asleep(std::uint32_t id, bool asleep) {
    if (asleep_.empty()) asleep_.assign(t_.size(), 0);
    asleep_[id] = asleep ? 1 : 0;
  }
  void count_pair() { ++collisions_; }
  std::uint64_t collisions() const { return collisions_; }
  Sample at(double T) {
    const std::size_t n = t_.size();
    for (std::size_t k = 0; k < n; ++k) {
      if (!asleep_.empty() && asleep_[k] != 0) {  // a resting grain stays where it fell asleep
        sr_[k] = r_[k];
        sv_[k] = {};
        continue;
      }
      const double dt = T - t_[k];
      Vec2 r{r_[k].x + (v_[k].x + 0.5 * g_.x * dt) * dt, r_[k].y + (v_[k].y + 0.5 * g_.y * dt) * dt};
      if (periodic_) {
        r.x -= W_ * std::floor((r.x - x0_) / W_);
        r.y -= H_ * std::floor(r.y / H_);
      }
      sr_[k] = r;
      sv_[k] = {v_[k].x + g_.x * dt, v_[k].y + g_.y * dt};
    }
    return {T, collisions_, sr_, sv_, radius_, mass_, asleep_};
  }

 private:
  Vec2 g_;
  bool periodic_ = false;
  double W_ = 1, H_ = 1, x0_ = 0;
  std::vector<double> t_;
  std::vector<Vec2> r_, v_;
  std::vector<double> radius_, mass_;
  std::vector<std::uint8_t> asleep_;  // empty: every grain awake
  std::vector<Vec2> sr_, sv_;
  std::uint64_t collisions_ = 0;
};

// Everything the reader knows about an open stream. StreamReader::Impl is
// this under the reader's private name; replay's strategies take it as a
// ReaderState so that they can be free functions of stream_replay.cpp.
struct ReaderState {
  std::string path;
  Hid file;
  StreamInfo info;
  bool on[kNumCols] = {};
  Hid ds[kNumCols];
  std::uint64_t rows = 0;
  std::uint64_t block_rows = 65536;
  std::vector<std::uint64_t> index_rows, kf_rows;
  std::vector<double> index_times, kf_times;
  Snapshot initial;
  Hid xfer_unchecked;  // dataset transfer without checksum verification
  hid_t xfer = H5P_DEFAULT;
  bool verify_edc = true;
  // Filtered columns are read a chunk at a time with H5Dread_chunk and
  // decoded here (shuffle, deflate, Fletcher-32), into buffers that are kept:
  // no per-chunk allocation, and the chunk at a block boundary is decoded once.
  struct Direct {
    bool on = false;
    std::vector<H5Z_filter_t> filters;  // in pipeline (write) order
    std::vector<std::size_t> shuffle_size;
    std::size_t elem = 0, width = 1;  // bytes per stored value, values per row
    std::uint64_t cached = std::numeric_limits<std::uint64_t>::max();
    std::vector<unsigned char> chunk;  // the decoded chunk `cached`
  };
  mutable Direct direct[kNumCols];
  mutable std::vector<unsigned char> raw_buf, tmp_buf;
  void setup_direct(int c);
  void decode_chunk(int c, std::uint64_t k) const;

  std::string where(const std::string& object) const { return path + ": " + object; }

  void open();
  // open()'s steps, in order.
  void open_file();
  void check_kind();
  void read_initial();
  void read_events(std::uint64_t com[3]);
  bool open_column(const Hid& eg, int c, const std::string& precision);
  void read_index(const std::uint64_t com[3]);
  hid_t group(const char* name) const;
  void read_column(int c, std::uint64_t first, std::uint64_t count, void* buf) const;
  void read_block(std::uint64_t first, std::uint64_t count, const bool need[kNumCols], Block& b) const;
  std::uint64_t valid_prefix(std::uint64_t first, std::uint64_t count, const bool need[kNumCols]) const;
  double time_of(std::uint64_t row) const;
  std::uint64_t bound_time(double T, bool strict) const;
  // Whether row k of b can be delivered (finite, ordered time; kind, ids,
  // outcome and wall in range); check_row says what is wrong ("" if nothing).
  bool row_ok(const Block& b, std::size_t k, double prev_time) const {
    const double t = b.time[k];
    const std::uint8_t kind = b.kind[k];
    return t >= prev_time && t <= time_limit() && kind <= 4 && b.i[k] < info.grains &&
           (kind != 0 || (b.j[k] < info.grains && b.j[k] != b.i[k])) &&
           ((kind != 2 && kind != 4) || b.outcome[k] <= 1) && (kind != 1 || b.wall.empty() || b.wall[k] <= 3);
  }
  std::string check_row(const Block& b, std::size_t k, double prev_time) const;
  // No event is later than a closed stream's recorded end time (a flipped
  // exponent bit makes a huge but finite time, which every mode refuses here).
  double time_limit() const {
    return info.complete && std::isfinite(info.time_end) ? info.time_end : std::numeric_limits<double>::max();
  }
  Engine engine_at(int keyframe) const;  // -1: the initial state
  Snapshot state_at_keyframe(int keyframe) const;
};

}  // namespace granular::detail::stream

namespace granular {

struct StreamReader::Impl : detail::stream::ReaderState {};

}  // namespace granular
