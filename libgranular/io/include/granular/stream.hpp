// granular — event streams: record a run to one HDF5 file, read it back, and
// replay it through the same Observer interface, so that any estimator gives
// the same result online (attached to the engine) and offline (on the file).
//
// Recording:
//
//     granular::Engine engine(scene);
//     granular::Recorder rec("run.h5", engine, {.profile = granular::StreamProfile::kMinimal});
//     engine.attach(&rec);                  // right after construction: the recorder
//     engine.run({.collisions = 1'000'000}); // has stored the state it was built with
//     rec.close();                           // flush and mark complete (the destructor does it too, silently)
//
// The recorder stores the scene, the state at construction (grains, and the
// engine's complete state, so that replay can re-simulate), and one row per
// pair collision, wall collision, sieve event and injection, in order. At the
// end of every Engine::run() call after keyframe_every rows it also stores the
// engine's complete state again (a keyframe), so replay can start near any
// event without re-simulating from the start.
//
// Replaying:
//
//     granular::StreamReader stream("run.h5");     // throws StreamError on a bad file
//     stream.replay({&estimator}, {.sample_interval = 0.1});
//
// The file format is docs/format.md; the command-line tools are
// `granular run --record`, `granular info` and `granular replay` (docs/cli.md).
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "granular/engine.hpp"
#include "granular/events.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"

namespace granular {

// Every failure to write or read a stream; what() is one line
// "FILE: OBJECT: what is wrong", e.g. "run.h5: /events/time: dataset missing".
class StreamError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// The kind column's values (docs/format.md).
enum class EventKind : std::uint8_t { kPair = 0, kWall = 1, kSieve = 2, kInjection = 3, kRest = 4 };

enum class StreamProfile {
  kFull,     // every column
  kMinimal,  // time, kind, i, j, outcome: replay re-simulates the rest exactly
};

enum class StreamPrecision { kFloat64, kFloat32 };  // of the position/velocity/... columns (time is always float64)

struct RecorderOptions {
  StreamProfile profile = StreamProfile::kFull;
  // Columns recorded on top of the profile's (names: stream_columns()). The
  // minimal columns are always recorded.
  std::vector<std::string> columns{};
  StreamPrecision precision = StreamPrecision::kFloat64;
  // Rows between flushes of the file to disk; a killed run keeps every row up
  // to its last flush. 0: flush only at close(). Flushes fall on chunk
  // boundaries: chunk_rows is lowered to flush_every if larger, and
  // flush_every rounded up to a whole number of chunks.
  std::uint64_t flush_every = 1'000'000;
  // Deflate level 0-9 (with byte shuffling) of the time and real columns; 0:
  // none. Integer columns are always bit-packed (lossless). Costly: see
  // docs/performance.md (minimal profile: 12 -> 8.4 bytes/event for ~10% more CPU).
  int compression = 0;
  bool checksum = true;  // Fletcher-32 per chunk of every column that is not deflated (deflate has its own check)
  std::uint64_t chunk_rows = 16384;          // rows per HDF5 chunk
  std::uint64_t index_every = 65536;         // rows per index entry (event number, time)
  std::uint64_t keyframe_every = 1'000'000;  // rows between keyframes (0: only the initial state)
  std::string author{};                      // /h5md/author name (default: $USER, else "unknown")
};

// The names of every column, in file order (docs/format.md).
std::vector<std::string> stream_columns();
// The columns a profile records (before RecorderOptions::columns are added).
std::vector<std::string> profile_columns(StreamProfile profile);

// An observer that writes the run to one HDF5 file. Construct it with the
// engine it will record (it stores that engine's state at once) and attach it
// to that engine before running it. Not copyable; keep it alive while the
// engine runs. Errors (cannot create or write the file) throw StreamError;
// an error while the engine runs propagates out of Engine::run.
class Recorder final : public Observer {
 public:
  Recorder(const std::string& path, const Engine& engine, const RecorderOptions& options = {});
  ~Recorder() override;  // close(); errors are swallowed there: call close() to see them
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  std::uint32_t wants() const override;
  void on_attach(const Scene& scene, const Sample& state) override;
  void on_pair(const PairCollision& e) override;
  void on_wall(const WallCollision& e) override;
  void on_sieve(const SieveEvent& e) override;
  void on_injection(const Injection& e) override;
  void on_rest(const RestChange& e) override;
  void on_run_end(double time) override;

  void close();  // write and flush every row, record the totals, mark the stream complete; idempotent

  const std::string& path() const;
  std::uint64_t rows() const;  // rows recorded so far (buffered ones included)
  std::vector<std::string> columns() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// What a stream holds (StreamReader::info()).
struct StreamColumn {
  std::string name;
  std::string type;    // "float64", "float32", "uint8", "uint32"
  int components = 1;  // 2 for vectors (datasets of shape (rows, 2))
  std::string unit;
  std::uint64_t stored_bytes = 0;  // bytes on disk (after compression)
};

struct StreamInfo {
  std::string path;
  Scene scene;
  std::string creator;  // "granular 0.1.0"
  std::string author;
  int version_major = 0, version_minor = 0;  // format version
  std::string profile;                       // "full", "minimal" or "custom"
  StreamPrecision precision = StreamPrecision::kFloat64;
  int compression = 0;
  bool checksum = false;
  std::uint64_t chunk_rows = 0, flush_every = 0, index_every = 0, keyframe_every = 0;
  std::vector<StreamColumn> columns;
  std::uint64_t grains = 0;
  std::uint64_t events = 0;  // rows readable (up to the last flush of an incomplete stream)
  bool complete = false;     // closed by its writer (false: killed, or still being written)
  // Rows of each kind (read from the totals of a complete stream; otherwise
  // counted when counts_known is set by StreamReader::verify()).
  bool counts_known = false;
  std::uint64_t pairs = 0, walls = 0, sieve_reflections = 0, sieve_escapes = 0, injections = 0;
  std::uint64_t rest_changes = 0;      // rows of kind 4 (sleeps and wakes; format 1.3)
  double time_start = 0.0;             // [time] the state the recording started from
  double time_end = 0.0;               // [time] engine time at the end (incomplete: last row's time)
  std::uint64_t collisions_start = 0;  // the engine's pair-collision count at time_start
  std::uint64_t file_bytes = 0;
  std::uint64_t event_bytes = 0;                   // bytes of the event columns on disk
  std::uint64_t index_entries = 0, keyframes = 0;  // keyframes after the initial state
  bool columns_complete = false;                   // every column at float64: replay from the columns is exact
};

// The result of a full read of every row (StreamReader::verify()).
struct StreamCheck {
  bool ok = true;
  std::uint64_t rows_checked = 0;
  std::vector<std::string> problems;  // one line each (at most 20)
};

// Raw rows as stored (float32 columns widened to double). Columns the stream
// does not hold are empty.
struct EventColumns {
  std::uint64_t first = 0, count = 0;
  std::vector<double> time;
  std::vector<std::uint8_t> kind, wall, outcome;
  std::vector<std::uint32_t> i, j;
  std::vector<Vec2> r1, r2, v1_before, v2_before, v1_after, v2_after, q;
  std::vector<double> distance, restitution, energy_lost;
};

enum class ReplayMode {
  kAuto,        // kColumns when every column is recorded at float64, else kResimulate
  kColumns,     // records built from the stored columns (fast; needs r1, r2, v1_after, v2_after, distance)
  kResimulate,  // restore the engine from the stored state and re-run it, checking every event against the stream
};

// Which rows to deliver: rows with from_event <= row < to_event and
// from_time <= time <= to_time (rows are numbered from 0 in stream order).
struct ReplayRange {
  std::uint64_t from_event = 0;
  std::uint64_t to_event = std::numeric_limits<std::uint64_t>::max();
  double from_time = -std::numeric_limits<double>::infinity();
  double to_time = std::numeric_limits<double>::infinity();
};

struct ReplayProgress {
  std::uint64_t events_done = 0, events_total = 0;
  double time = 0.0;
};

struct ReplayOptions {
  ReplayRange range{};
  // Samples every `sample_interval` of simulated time from the start of the
  // range (0: none), as Engine::set_sample_interval would give them.
  double sample_interval = 0.0;
  ReplayMode mode = ReplayMode::kAuto;
  // Stop quietly at the last valid row instead of failing on a corrupt one
  // (ReplayResult::stopped_early and ::warning say so).
  bool up_to_last_valid = false;
  // Check the chunks' Fletcher-32 checksums while reading (a corrupt chunk is
  // then an error, never a wrong value). false: faster replay of an
  // uncompressed stream, e.g. one that StreamReader::verify() has checked.
  bool verify_checksums = true;
  std::function<void(const ReplayProgress&)> progress{};  // called every ~1M rows
};

struct ReplayResult {
  ReplayMode mode = ReplayMode::kColumns;        // the mode used
  std::uint64_t first_event = 0, end_event = 0;  // rows [first_event, end_event) were delivered
  std::uint64_t samples = 0;
  double time_start = 0.0, time_end = 0.0;  // on_attach time and on_run_end time
  bool stream_complete = true;              // false: the stream's writer did not close it
  bool stopped_early = false;               // up_to_last_valid cut the range at a corrupt row
  std::string warning;                      // one line, when stopped_early
  std::uint64_t events() const { return end_event - first_event; }
};

// Reads a stream written by Recorder (also one still being written, or whose
// writer was killed: it then holds the rows up to the writer's last flush).
// Opening checks what the file is (kind, version, every object the format
// needs) and throws StreamError with one line naming the file, the object and
// the problem.
class StreamReader {
 public:
  explicit StreamReader(const std::string& path);
  ~StreamReader();
  StreamReader(StreamReader&&) noexcept;
  StreamReader& operator=(StreamReader&&) noexcept;

  const StreamInfo& info() const;
  // Reads every row of every column (checksums, kinds, ids, time order,
  // index and keyframes); fills the per-kind counts of info().
  StreamCheck verify(const std::function<void(const ReplayProgress&)>& progress = {});
  // Rows [first, first + count) clipped to the stream.
  EventColumns read(std::uint64_t first, std::uint64_t count);
  Snapshot initial_state() const;
  // Delivers on_attach (the state at the start of the range), the events of
  // the range in order with samples interleaved, and on_run_end, to every
  // observer (each gets the kinds it wants()).
  ReplayResult replay(const std::vector<Observer*>& observers, const ReplayOptions& options = {});

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

const char* replay_mode_name(ReplayMode mode);  // "auto", "columns", "resimulate"

}  // namespace granular
