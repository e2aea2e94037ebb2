// granular — StreamReader::verify: every row of an event stream read and
// checked (its own fields, its time's order, the row index), the keyframes
// against their events, and the totals recorded at close against the rows
// counted (`granular verify`, docs/cli.md; the checks, docs/format.md). The reading and decoding are
// stream_reader.cpp's.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <string>

#include "granular/stream.hpp"
#include "h5.hpp"
#include "stream_format.hpp"
#include "stream_reader_impl.hpp"

namespace granular {

using namespace detail::stream;  // NOLINT(google-build-using-namespace): the format's names

namespace {

// What verify gathers while it reads the rows: the problems (at most 20, a
// repeat of the last one dropped), the rows of each kind, the sieve escapes,
// the latest time seen and the next index entry to compare.
struct VerifyTally {
  StreamCheck out;
  std::uint64_t counts[5] = {0, 0, 0, 0, 0}, escapes = 0;
  double prev = 0.0;
  std::size_t next_index = 0;

  void problem(const std::string& what) {
    out.ok = false;
    if (out.problems.size() < 20 && (out.problems.empty() || out.problems.back() != what)) out.problems.push_back(what);
  }
};

// The rows of one block: each row's own checks, the counts, and the index
// entries that fall on its rows.
void verify_block(const ReaderState& m, const Block& b, VerifyTally& t) {
  for (std::uint64_t k = 0; k < b.count; ++k) {
    if (!m.row_ok(b, k, t.prev)) t.problem(m.where("/events") + ": " + m.check_row(b, k, t.prev));
    const std::uint8_t kind = b.kind[k];
    if (kind <= 4) ++t.counts[kind];
    if (kind == 2 && b.outcome[k] == 1) ++t.escapes;
    if (std::isfinite(b.time[k])) t.prev = std::max(t.prev, b.time[k]);
    const std::uint64_t row = b.first + k;
    while (t.next_index < m.index_rows.size() && m.index_rows[t.next_index] < row) ++t.next_index;
    if (t.next_index < m.index_rows.size() && m.index_rows[t.next_index] == row &&
        m.index_times[t.next_index] != b.time[k]) {
      t.problem(m.where("/index/time") + ": entry " + std::to_string(t.next_index) + " = " +
                fmt_time(m.index_times[t.next_index]) + " but event " + std::to_string(row) + " has time " +
                fmt_time(b.time[k]));
    }
  }
}

// After the rows: the keyframes no earlier than their events, the totals
// recorded at close against the rows counted; the counted totals become the
// stream's.
void verify_totals(ReaderState& m, VerifyTally& t) {
  for (std::size_t k = 0; k < m.kf_rows.size(); ++k) {
    const double t_row = m.kf_rows[k] > 0 && m.kf_rows[k] <= m.rows ? m.time_of(m.kf_rows[k] - 1) : m.info.time_start;
    if (m.kf_times[k] < t_row) {
      t.problem(m.where("/keyframes/time") + ": keyframe " + std::to_string(k) + " is earlier than its event");
    }
  }
  const std::uint64_t* counts = t.counts;
  const std::uint64_t escapes = t.escapes;
  const std::uint64_t reflections = counts[2] - escapes;
  if (m.info.counts_known &&
      (m.info.pairs != counts[0] || m.info.walls != counts[1] || m.info.sieve_reflections != reflections ||
       m.info.sieve_escapes != escapes || m.info.injections != counts[3] ||
       (m.info.version_minor >= 3 && m.info.rest_changes != counts[4]))) {
    t.problem(m.where("/events") + ": the totals recorded at close differ from the rows counted");
  }
  if (escapes != counts[3] && m.info.complete) {
    t.problem(m.where("/events") + ": " + std::to_string(escapes) + " sieve escapes but " + std::to_string(counts[3]) +
              " injections");
  }
  m.info.pairs = counts[0];
  m.info.walls = counts[1];
  m.info.sieve_reflections = reflections;
  m.info.sieve_escapes = escapes;
  m.info.injections = counts[3];
  m.info.rest_changes = counts[4];
  m.info.counts_known = true;
}

}  // namespace

StreamCheck StreamReader::verify(const std::function<void(const ReplayProgress&)>& progress) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  Impl& m = *impl_;
  VerifyTally t;
  t.prev = m.info.time_start;
  bool need[kNumCols];
  for (int c = 0; c < kNumCols; ++c) need[c] = m.on[c];
  Block b;
  std::uint64_t last_progress = 0;
  for (std::uint64_t a = 0; a < m.rows;) {
    const std::uint64_t n = std::min(m.block_rows, m.rows - a);
    try {
      m.read_block(a, n, need, b);
    } catch (const StreamError& e) {
      t.problem(e.what());
      const std::uint64_t ok = m.valid_prefix(a, n, need);  // check what is readable, then skip the bad chunk
      if (ok > 0) m.read_block(a, ok, need, b);
      if (ok == 0) {
        a = (a / m.info.chunk_rows + 1) * m.info.chunk_rows;
        t.out.rows_checked = std::min(a, m.rows);
        continue;
      }
    }
    verify_block(m, b, t);
    a = b.first + b.count;
    t.out.rows_checked = a;
    if (progress && a - last_progress >= (1u << 20)) {
      last_progress = a;
      progress({a, m.rows, t.prev});
    }
  }
  verify_totals(m, t);
  return t.out;
}

}  // namespace granular
