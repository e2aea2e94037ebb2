// granular — StreamReader::replay: the range to replay, then one of its two
// strategies (docs/format.md, "Replay"):
// - from the columns (ColumnReplay): rows are read a block at a time and
//   delivered as records; samples are reconstructed from the trajectory by a
//   Tracker;
// - by re-simulation (replay_resimulate): the engine is restored from the
//   stored state and run again, its only observer a Gate that checks every
//   event against the stream and forwards the range's events.
// Both deliver through one Dispatch, as the engine does.
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "granular/dispatch.hpp"
#include "granular/stream.hpp"
#include "h5.hpp"
#include "stream_format.hpp"
#include "stream_reader_impl.hpp"

namespace granular {

using namespace detail::stream;  // NOLINT(google-build-using-namespace): the format's names

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Where a replay starts and stops.
struct Span {
  std::uint64_t r0 = 0, r1 = 0;  // rows [r0, r1)
  double t0 = 0, t_end = 0;      // on_attach time, on_run_end time
  int keyframe = -1;             // the stored state replay starts from (-1: initial)
  std::uint64_t kf_row = 0;
  double kf_time = 0;
};

// Checksum checking as the replay's options say, for this replay only.
class ChecksumScope {
 public:
  ChecksumScope(ReaderState& m, bool check) : m_(m) {
    m_.xfer = check ? H5P_DEFAULT : m_.xfer_unchecked.get();
    m_.verify_edc = check;
  }
  ~ChecksumScope() {
    m_.xfer = H5P_DEFAULT;
    m_.verify_edc = true;
  }
  ChecksumScope(const ChecksumScope&) = delete;
  ChecksumScope& operator=(const ChecksumScope&) = delete;

 private:
  ReaderState& m_;
};

// The mode `requested` resolves to; refuses replay from the columns of a
// profile that lacks the ones it needs.
ReplayMode resolve_mode(const ReaderState& m, ReplayMode requested) {
  const StreamInfo& in = m.info;
  ReplayMode mode = requested;
  if (mode == ReplayMode::kAuto) mode = in.columns_complete ? ReplayMode::kColumns : ReplayMode::kResimulate;
  if (mode == ReplayMode::kColumns) {
    for (int c : {kR1, kR2, kV1a, kV2a, kDistance}) {
      if (!m.on[c]) {
        fail(m.path, std::string("replay from the columns needs column ") + kColumns[c].name + " (profile " +
                         in.profile + "): replay by re-simulation instead");
      }
    }
  }
  return mode;
}

// The range's rows and times, and the latest stored state at or before its start.
Span plan_span(const ReaderState& m, const ReplayRange& rg) {
  const StreamInfo& in = m.info;
  Span sp;
  if (rg.from_event > m.rows && rg.from_event != std::numeric_limits<std::uint64_t>::max()) {
    fail(m.path, "from event " + std::to_string(rg.from_event) + " is beyond the stream's " + std::to_string(m.rows) +
                     " events");
  }
  sp.r0 = std::min(rg.from_event, m.rows);
  if (rg.from_time > -kInf) sp.r0 = std::max(sp.r0, m.bound_time(rg.from_time, false));
  sp.r1 = std::min(rg.to_event, m.rows);
  if (rg.to_time < kInf) sp.r1 = std::min(sp.r1, m.bound_time(rg.to_time, true));
  sp.r1 = std::max(sp.r1, sp.r0);
  sp.t0 = in.time_start;
  if (rg.from_time > -kInf && std::isfinite(rg.from_time)) sp.t0 = std::max(sp.t0, rg.from_time);
  if (rg.from_event > 0 && sp.r0 < m.rows && sp.r0 == rg.from_event) sp.t0 = std::max(sp.t0, m.time_of(sp.r0));
  if (rg.from_event > 0 && sp.r0 == m.rows) sp.t0 = std::max(sp.t0, in.time_end);
  sp.t_end = in.time_end;
  if (rg.to_time < kInf) sp.t_end = std::min(sp.t_end, rg.to_time);
  if (rg.to_event < m.rows) sp.t_end = std::min(sp.t_end, sp.r1 > sp.r0 ? m.time_of(sp.r1 - 1) : sp.t0);
  sp.t_end = std::max(sp.t_end, sp.t0);
  for (std::size_t k = 0; k < m.kf_rows.size(); ++k) {
    if (m.kf_rows[k] <= sp.r0 && m.kf_times[k] <= sp.t0) {
      sp.keyframe = static_cast<int>(k);
      sp.kf_row = m.kf_rows[k];
      sp.kf_time = m.kf_times[k];
    }
  }
  if (sp.keyframe < 0) sp.kf_time = in.time_start;
  return sp;
}

// What both strategies share: the reader, the observers, the options, the
// range, and the result they fill in.
struct Replay {
  ReaderState& m;
  const Dispatch& obs;
  const ReplayOptions& opt;
  Span sp;
  double dt;         // the sample interval (0: no samples)
  bool exact_start;  // the range starts exactly at its stored state
  ReplayResult res;
  std::uint64_t last_progress;

  void report(std::uint64_t row, double t) {
    if (opt.progress && row - last_progress >= (1u << 20)) {
      last_progress = row;
      opt.progress({row - sp.r0, sp.r1 - sp.r0, t});
    }
  }
  void stop_early(const StopAt& s) {
    res.stopped_early = true;
    res.end_event = std::max(sp.r0, std::min(s.row, sp.r1));
    res.warning = s.why + ": replayed " + fmt_rows(sp.r0, res.end_event) + " only (up to the last valid event)";
  }
};

// ---------------------------------------------------------------------------
// Replay from the columns

class ColumnReplay {
 public:
  explicit ColumnReplay(Replay& rp)
      : rp_(rp),
        m_(rp.m),
        sp_(rp.sp),
        dt_(rp.dt),
        track_(rp.dt > 0 || !rp.exact_start),
        row_(rp.sp.kf_row),
        prev_(rp.sp.kf_time),
        stop_row_(rp.sp.r1) {
    need_[kR1] = need_[kR2] = need_[kV1a] = need_[kV2a] = need_[kDistance] = true;  // the tracker's
    ij_.mass = m_.info.scene.mass;
  }

  void run() {
    try {
      if (track_) advance_to_start();
      for (int c = 0; c < kNumCols; ++c) need_[c] = true;
      attach();
      // Samples at the absolute times k * dt after the start, as
      // Engine::set_sample_interval schedules them.
      k_sample_ = dt_ > 0 ? std::floor(sp_.t0 / dt_) + 1.0 : 0.0;
      next_sample_ = dt_ > 0 ? k_sample_ * dt_ : kInf;
      deliver_range();
      if (rp_.res.stopped_early) rp_.res.time_end = sp_.t_end = std::max(sp_.t0, prev_);
      if (dt_ > 0) samples_until(sp_.t_end);
    } catch (StopAt& s) {  // the range's start is not readable
      rp_.stop_early(s);
      rp_.res.end_event = sp_.r0;
      rp_.obs.attach(m_.info.scene, m_.initial.view());
    }
    rp_.obs.run_end(sp_.t_end);
  }

 private:
  // Reads rows [a, a + n) into b_; at a bad block with up_to_last_valid,
  // reads its valid prefix and throws StopAt at the first bad row.
  void read(std::uint64_t a, std::uint64_t n) {
    try {
      m_.read_block(a, n, need_, b_);
    } catch (const StreamError& e) {
      if (!rp_.opt.up_to_last_valid) throw;
      const std::uint64_t ok = m_.valid_prefix(a, n, need_);
      if (ok > 0) m_.read_block(a, ok, need_, b_);
      throw StopAt{a + ok, e.what()};
    }
  }

  // Row k of b_ moved the grains it names: the tracker follows.
  void apply(std::size_t k) {
    const std::uint32_t i = b_.i[k];
    switch (b_.kind[k]) {
      case 0:
        tr_.set(i, b_.time[k], b_.vec[kR1][k], b_.vec[kV1a][k]);
        tr_.set(b_.j[k], b_.time[k], b_.vec[kR2][k], b_.vec[kV2a][k]);
        tr_.count_pair();
        break;
      case 1:
        tr_.set(i, b_.time[k], b_.vec[kR1][k], b_.vec[kV1a][k]);
        break;
      case 2:
        if (b_.outcome[k] == 0) tr_.set(i, b_.time[k], b_.vec[kR1][k], b_.vec[kV1a][k]);
        break;
      case 4:
        tr_.set(i, b_.time[k], b_.vec[kR1][k], Vec2{});
        tr_.set_asleep(i, b_.outcome[k] == 1);
        break;
      default:
        tr_.set(i, b_.time[k], b_.vec[kR1][k], b_.vec[kV1a][k]);
        tr_.set_radius(i, b_.real[kDistance][k]);
        break;
    }
  }

  // Brings the tracker from the stored state to the start of the range.
  void advance_to_start() {
    tr_.init(m_.info.scene, m_.state_at_keyframe(sp_.keyframe));
    while (row_ < sp_.r0) {
      const std::uint64_t n = std::min(m_.block_rows, sp_.r0 - row_);
      read(row_, n);
      for (std::size_t k = 0; k < b_.count; ++k) {
        const std::string bad = m_.check_row(b_, k, prev_);
        if (!bad.empty()) fail(m_.where("/events"), bad);
        prev_ = b_.time[k];
        apply(k);
      }
      row_ += n;
    }
  }

  // on_attach with the state at the range's start: the stored one when the
  // range starts there, else the tracker's.
  void attach() {
    const Scene& scene = m_.info.scene;
    if (rp_.exact_start && sp_.keyframe < 0) {
      rp_.obs.attach(scene, m_.initial.view());
    } else if (rp_.exact_start && !track_) {
      attach_state_ = m_.state_at_keyframe(sp_.keyframe);
      rp_.obs.attach(scene, attach_state_.view());
    } else {
      rp_.obs.attach(scene, tr_.at(sp_.t0));
    }
  }

  void samples_until(double t) {
    while (next_sample_ <= t && next_sample_ <= sp_.t_end) {
      rp_.obs.sample(tr_.at(next_sample_));
      ++rp_.res.samples;
      k_sample_ += 1.0;
      next_sample_ = k_sample_ * dt_;
    }
  }

  // Every valid row of the range, in blocks, with the samples between them.
  void deliver_range() {
    row_ = sp_.r0;
    while (row_ < stop_row_) {
      const std::uint64_t n = std::min(m_.block_rows, stop_row_ - row_);
      try {
        read(row_, n);
      } catch (StopAt& s) {
        stop_row_ = s.row;  // the valid rows of this block are in b_: deliver them, then stop
        if (b_.first != row_ || b_.count != stop_row_ - row_) b_.count = 0;
        rp_.stop_early(s);
      }
      for (std::size_t k = 0; k < b_.count; ++k) {
        if (!m_.row_ok(b_, k, prev_)) {
          const std::string bad = m_.check_row(b_, k, prev_);
          if (!rp_.opt.up_to_last_valid) fail(m_.where("/events"), bad);
          stop_row_ = b_.first + k;
          rp_.stop_early({stop_row_, m_.where("/events") + ": " + bad});
          break;
        }
        const double t = b_.time[k];
        prev_ = t;
        if (dt_ > 0) samples_until(t);
        deliver(k, t);
        if (dt_ > 0) apply(k);  // the samples' trajectory
      }
      row_ = std::min(row_ + n, stop_row_);
      rp_.report(row_, prev_);
    }
  }

  // Row k of b_ as a record, to the observers that want its kind.
  void deliver(std::size_t k, double t) {
    const Dispatch& obs = rp_.obs;
    switch (b_.kind[k]) {
      case 0:
        if (obs.wants_pair()) {
          pc_.time = t;
          pc_.i = b_.i[k];
          pc_.j = b_.j[k];
          pc_.r1 = b_.vec[kR1][k];
          pc_.r2 = b_.vec[kR2][k];
          pc_.v1_before = b_.vec[kV1b][k];
          pc_.v2_before = b_.vec[kV2b][k];
          pc_.v1_after = b_.vec[kV1a][k];
          pc_.v2_after = b_.vec[kV2a][k];
          pc_.q = b_.vec[kQ][k];
          pc_.distance = b_.real[kDistance][k];
          pc_.restitution = b_.real[kRestitution][k];
          pc_.energy_lost = b_.real[kEnergyLost][k];
          obs.pair(pc_);
        }
        break;
      case 1:
        if (obs.wants_wall()) {
          wc_.time = t;
          wc_.id = b_.i[k];
          wc_.wall = static_cast<Wall>(b_.wall[k]);
          wc_.r = b_.vec[kR1][k];
          wc_.v_before = b_.vec[kV1b][k];
          wc_.v_after = b_.vec[kV1a][k];
          wc_.restitution_t = b_.real[kRestitution][k];
          obs.wall(wc_);
        }
        break;
      case 2:
        if (obs.wants_sieve()) {
          se_.time = t;
          se_.id = b_.i[k];
          se_.outcome = static_cast<SieveOutcome>(b_.outcome[k]);
          se_.r = b_.vec[kR1][k];
          se_.v_before = b_.vec[kV1b][k];
          se_.v_after = b_.vec[kV1a][k];
          obs.sieve(se_);
        }
        break;
      case 4:
        if (obs.wants_rest()) {
          rc_.time = t;
          rc_.id = b_.i[k];
          rc_.r = b_.vec[kR1][k];
          rc_.v_before = b_.vec[kV1b][k];
          rc_.asleep = b_.outcome[k] == 1;
          obs.rest(rc_);
        }
        break;
      default:
        if (obs.wants_injection()) {
          ij_.time = t;
          ij_.id = b_.i[k];
          ij_.r = b_.vec[kR1][k];
          ij_.v = b_.vec[kV1a][k];
          ij_.radius = b_.real[kDistance][k];
          ij_.attempts = b_.j[k];
          obs.injection(ij_);
        }
        break;
    }
  }

  Replay& rp_;
  ReaderState& m_;
  Span& sp_;
  double dt_;
  bool track_;  // the tracker follows the trajectory (for samples, or to reach the start)
  Tracker tr_;
  bool need_[kNumCols] = {};
  Block b_;
  Snapshot attach_state_;
  std::uint64_t row_;
  double prev_;
  std::uint64_t stop_row_;
  double k_sample_ = 0, next_sample_ = kInf;
  PairCollision pc_;
  WallCollision wc_;
  SieveEvent se_;
  Injection ij_;
  RestChange rc_;
};

// ---------------------------------------------------------------------------
// Replay by re-simulation

// The gate is the engine's only observer: it checks every event against the
// stream and forwards the range's events and samples to the observers.
class Gate final : public Observer {
 public:
  Gate(Replay& rp, bool track)
      : rp_(rp),
        m_(rp.m),
        obs_(rp.obs),
        sp_(rp.sp),
        opt_(rp.opt),
        dt_(rp.dt),
        track_(track),
        res_(rp.res),
        row_(rp.sp.kf_row) {}
  std::uint32_t wants() const override {
    return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents | kRestEvents | (dt_ > 0 ? kSampleEvents : 0u);
  }
  void start(const Snapshot& s) {
    if (track_)
      tr_.init(m_.info.scene, s);
    else
      attach_ = s;
  }
  void on_pair(const PairCollision& e) override {
    if (!check(e.time, 0, e.i, e.j, 0)) return;
    if (in_range()) {
      last_ = e.time;
      guard([&] { obs_.pair(e); });
    } else if (track_) {
      tr_.set(e.i, e.time, e.r1, e.v1_after);
      tr_.set(e.j, e.time, e.r2, e.v2_after);
      tr_.count_pair();
    }
    next();
  }
  void on_wall(const WallCollision& e) override {
    if (!check(e.time, 1, e.id, 0, 0)) return;
    if (in_range()) {
      last_ = e.time;
      guard([&] { obs_.wall(e); });
    } else if (track_) {
      tr_.set(e.id, e.time, e.r, e.v_after);
    }
    next();
  }
  void on_sieve(const SieveEvent& e) override {
    if (!check(e.time, 2, e.id, 0, static_cast<std::uint8_t>(e.outcome))) return;
    if (in_range()) {
      last_ = e.time;
      guard([&] { obs_.sieve(e); });
    } else if (track_ && e.outcome == SieveOutcome::kReflected) {
      tr_.set(e.id, e.time, e.r, e.v_after);
    }
    next();
  }
  void on_injection(const Injection& e) override {
    if (!check(e.time, 3, e.id, e.attempts, 0)) return;
    if (in_range()) {
      last_ = e.time;
      guard([&] { obs_.injection(e); });
    } else if (track_) {
      tr_.set(e.id, e.time, e.r, e.v);
      tr_.set_radius(e.id, e.radius);
    }
    next();
  }
  void on_rest(const RestChange& e) override {
    if (!check(e.time, 4, e.id, 0, e.asleep ? 1 : 0)) return;
    if (in_range()) {
      last_ = e.time;
      guard([&] { obs_.rest(e); });
    } else if (track_) {
      tr_.set(e.id, e.time, e.r, Vec2{});
      tr_.set_asleep(e.id, e.asleep);
    }
    next();
  }
  void on_sample(const Sample& s) override {
    if (done_ || s.time > sp_.t_end || s.time <= sp_.t0) return;
    open();
    guard([&] { obs_.sample(s); });
    ++res_.samples;
    last_ = std::max(last_, s.time);
  }
  void open() {
    if (opened_) return;
    opened_ = true;
    if (track_) {
      const Sample s = tr_.at(sp_.t0);
      guard([&] { obs_.attach(m_.info.scene, s); });
    } else {
      const Sample s = attach_.view();
      guard([&] { obs_.attach(m_.info.scene, s); });
    }
  }
  std::uint64_t row() const { return row_; }
  // An exception thrown by one of the observers: it passes through the
  // engine's run() and is rethrown as it was, not as a replay error.
  const std::exception_ptr& observer_error() const { return observer_error_; }
  double last_time() const { return last_; }  // of the last event or sample delivered
  void finish() { done_ = true; }

 private:
  void guard(const std::function<void()>& f) {
    try {
      f();
    } catch (...) {
      observer_error_ = std::current_exception();
      throw;
    }
  }
  bool in_range() {
    if (row_ >= sp_.r0 && row_ < sp_.r1) {
      open();
      return true;
    }
    return false;
  }
  void next() {
    ++row_;
    rp_.report(row_, t_);
  }
  // False for events past the stream's end (the engine runs a hair past
  // the end time to be sure to reach it); throws on a mismatch.
  bool check(double t, std::uint8_t kind, std::uint32_t i, std::uint32_t j, std::uint8_t outcome) {
    if (done_ || row_ >= m_.rows) return false;
    if (row_ < b_.first || row_ >= b_.first + b_.count) {
      const bool need[kNumCols] = {};
      const std::uint64_t n = std::min(m_.block_rows, m_.rows - row_);
      try {
        m_.read_block(row_, n, need, b_);
      } catch (const StreamError& e) {
        if (!opt_.up_to_last_valid) throw;
        throw StopAt{row_ + m_.valid_prefix(row_, n, need), e.what()};
      }
    }
    const std::size_t k = row_ - b_.first;
    const bool jm = kind == 0 || kind == 3;  // j is recorded for pairs and injections
    if (b_.time[k] != t || b_.kind[k] != kind || b_.i[k] != i || (jm && b_.j[k] != j) ||
        ((kind == 2 || kind == 4) && b_.outcome[k] != outcome)) {
      std::ostringstream os;
      os << "event " << row_ << ": re-simulation gives " << kind_name(kind) << " " << i;
      if (kind == 0) os << "-" << j;
      os << " at t = " << fmt_time(t) << ", the stream holds " << kind_name(b_.kind[k]) << " " << b_.i[k];
      if (b_.kind[k] == 0) os << "-" << b_.j[k];
      os << " at t = " << fmt_time(b_.time[k])
         << " (the events do not follow from the stored state: a modified file, or a different build of the engine)";
      const std::string what = m_.where("/events") + ": " + os.str();
      if (opt_.up_to_last_valid) throw StopAt{row_, what};
      throw StreamError(what);
    }
    t_ = t;
    return true;
  }

  Replay& rp_;
  ReaderState& m_;
  const Dispatch& obs_;
  const Span& sp_;
  const ReplayOptions& opt_;
  double dt_;
  bool track_;
  ReplayResult& res_;
  std::uint64_t row_;
  double t_ = 0;
  double last_ = -kInf;
  bool opened_ = false, done_ = false;
  std::exception_ptr observer_error_;
  Block b_;
  Tracker tr_;
  Snapshot attach_;
};

void replay_resimulate(Replay& rp) {
  ReaderState& m = rp.m;
  const Span& sp = rp.sp;
  ReplayResult& res = rp.res;
  Engine engine = m.engine_at(sp.keyframe);
  Gate gate(rp, !rp.exact_start);
  gate.start(sp.keyframe < 0 && rp.exact_start ? m.initial : engine.snapshot());
  engine.attach(&gate);
  // The engine schedules samples at k * dt after the stored state's time;
  // the gate drops those before the range's start.
  if (rp.dt > 0) engine.set_sample_interval(rp.dt);
  const double margin = 1e-12 * std::max(1.0, std::abs(sp.t_end));
  try {
    if (sp.r1 > sp.kf_row || rp.dt > 0) {
      const double duration = (sp.t_end + margin) - engine.time();
      if (duration > 0) {
        try {
          engine.run({.duration = duration});
        } catch (const StreamError&) {
          throw;
        } catch (const StopAt&) {
          throw;
        } catch (const std::exception& e) {
          if (gate.observer_error()) throw;  // an observer's own error
          // The recorded run may have ended in the same way (e.g. a failed
          // injection): only an error before the range's end is one.
          if (gate.row() < sp.r1)
            fail(m.path, std::string("re-simulation failed at event ") + std::to_string(gate.row()) + ": " + e.what());
        }
      }
    }
    if (gate.row() < sp.r1) {
      fail(m.where("/events"), "re-simulation reached t = " + fmt_time(engine.time()) + " after event " +
                                   std::to_string(gate.row()) + ", before the range's end (event " +
                                   std::to_string(sp.r1) + "): the stream does not follow from its stored state");
    }
  } catch (const StopAt& s) {
    rp.stop_early(s);
    res.time_end = std::max(sp.t0, gate.last_time());
  }
  gate.finish();
  gate.open();
  rp.obs.run_end(res.time_end);
}

}  // namespace

ReplayResult StreamReader::replay(const std::vector<Observer*>& observers, const ReplayOptions& opt) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  ReaderState& m = *impl_;
  const Dispatch obs(observers, "StreamReader::replay");
  if (!(opt.sample_interval >= 0) || !std::isfinite(opt.sample_interval)) {
    throw std::invalid_argument("StreamReader::replay: sample_interval must be finite and >= 0");
  }
  const ChecksumScope checksums(m, opt.verify_checksums);
  const ReplayMode mode = resolve_mode(m, opt.mode);
  Replay rp{m, obs, opt, plan_span(m, opt.range), obs.wants_sample() ? opt.sample_interval : 0.0, false, {}, 0};
  const Span& sp = rp.sp;
  rp.exact_start = sp.r0 == sp.kf_row && sp.t0 == sp.kf_time;
  rp.last_progress = sp.r0;
  rp.res.mode = mode;
  rp.res.first_event = sp.r0;
  rp.res.end_event = sp.r1;
  rp.res.time_start = sp.t0;
  rp.res.time_end = sp.t_end;
  rp.res.stream_complete = m.info.complete;
  if (mode == ReplayMode::kColumns) {
    ColumnReplay(rp).run();
  } else {
    replay_resimulate(rp);
  }
  return rp.res;
}

}  // namespace granular
