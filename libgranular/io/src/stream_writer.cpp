// granular — Recorder: writes a run to an HDF5 event stream (docs/format.md).
//
// Layout in short: /h5md (H5MD metadata), /scene (as in a checkpoint),
// /initial (the grains at the start, and /initial/engine: the engine's
// complete state, as in a checkpoint), /events/<column> (one row per event,
// chunked, extendible, optionally compressed), /index (row and time every
// index_every rows), /keyframes (the engine's state at later run() ends).
//
// Crash safety: every object is created first, then the file goes into SWMR
// write mode (HDF5's single-writer/multiple-reader), in which HDF5 orders its
// metadata writes so that the file on disk is always a consistent file. Rows
// are buffered and written a whole chunk at a time; every flush_every rows (a
// whole number of chunks, so that no chunk holding flushed rows is ever
// written again) the file is flushed, and only then the row count in
// /events/committed is advanced (and flushed), so a reader never trusts rows
// that were not flushed. A killed
// writer leaves a file that opens (in SWMR-read mode) with every row up to
// its last flush; a still-running writer's file can be read the same way.
// close() leaves SWMR mode, reopens the file and writes the totals as
// attributes (complete = 1).
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "engine_group.hpp"
#include "granular/stream.hpp"
#include "granular/version.hpp"
#include "stream_format.hpp"

namespace granular {

using namespace detail::stream;  // NOLINT(google-build-using-namespace): the format's names

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

[[noreturn]] void fail(const std::string& where, const std::string& what) { throw StreamError(where + ": " + what); }

// The io layer (h5.hpp, engine_group.hpp) throws std::runtime_error; a stream reports StreamError.
template <typename F>
auto as_stream_error(F&& f) {
  try {
    return f();
  } catch (const StreamError&) {
    throw;
  } catch (const std::exception& e) {
    throw StreamError(e.what());
  }
}

Hid make_group(hid_t loc, const char* name, const std::string& where) {
  Hid g(H5Gcreate2(loc, name, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
  if (!g.ok()) fail(where, std::string("cannot create group ") + name);
  return g;
}

void attr_int2(hid_t loc, const char* name, const int v[2], const std::string& where) {
  hsize_t dims[1] = {2};
  Hid sp(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Hid a(H5Acreate2(loc, name, H5T_STD_I32LE, sp.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!sp.ok() || !a.ok() || H5Awrite(a.get(), H5T_NATIVE_INT, v) < 0)
    fail(where, std::string("cannot write attribute ") + name);
}

template <typename T>
void small_dataset(hid_t loc, const char* name, hid_t file_type, hid_t mem_type, const std::vector<T>& v, int comps,
                   const std::string& where) {
  hsize_t dims[2] = {v.size() / static_cast<std::size_t>(comps), static_cast<hsize_t>(comps)};
  Hid sp(H5Screate_simple(comps == 1 ? 1 : 2, dims, nullptr), H5Sclose);
  Hid d(H5Dcreate2(loc, name, file_type, sp.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!sp.ok() || !d.ok()) fail(where, std::string("cannot create dataset ") + name);
  if (!v.empty() && H5Dwrite(d.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
    fail(where, std::string("cannot write dataset ") + name);
  }
}

// /initial/asleep: which grains rest at the start (only in scenes with
// resting grains, whose snapshots say it).
void write_asleep(hid_t initial, const Snapshot& s, const std::string& where) {
  if (!s.asleep.empty()) small_dataset(initial, "asleep", H5T_STD_U8LE, H5T_NATIVE_UINT8, s.asleep, 1, where);
}

// An extendible dataset of shape (0, width...) growing along its first axis.
// Filters: `pack` (integer event columns) packs the values into the bits they
// need (HDF5's scale-offset filter, lossless for integers); `compression` > 0
// shuffles and deflates (the other columns); a column that is not deflated
// gets a Fletcher-32 checksum when `checksum` is set.
Hid extendible(hid_t loc, const char* name, hid_t file_type, hsize_t width, hsize_t chunk_rows, int compression,
               bool checksum, const std::string& where, bool pack = false) {
  const int rank = width == 0 ? 1 : 2;
  hsize_t dims[2] = {0, width}, maxdims[2] = {H5S_UNLIMITED, width}, chunk[2] = {chunk_rows, width};
  Hid sp(H5Screate_simple(rank, dims, maxdims), H5Sclose);
  Hid dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  bool ok = sp.ok() && dcpl.ok() && H5Pset_chunk(dcpl.get(), rank, chunk) >= 0;
  if (ok && pack) {
    ok = H5Pset_scaleoffset(dcpl.get(), H5Z_SO_INT, H5Z_SO_INT_MINBITS_DEFAULT) >= 0;
  } else if (ok && compression > 0) {
    ok = H5Pset_shuffle(dcpl.get()) >= 0 && H5Pset_deflate(dcpl.get(), static_cast<unsigned>(compression)) >= 0;
  }
  if (ok && checksum && (pack || compression == 0)) ok = H5Pset_fletcher32(dcpl.get()) >= 0;
  // Every row is written before it is declared (committed): chunks need no fill.
  ok = ok && H5Pset_fill_time(dcpl.get(), H5D_FILL_TIME_NEVER) >= 0;
  Hid d(ok ? H5Dcreate2(loc, name, file_type, sp.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT) : -1, H5Dclose);
  if (!d.ok()) fail(where, std::string("cannot create dataset ") + name);
  return d;
}

// Appends n rows (of `width` values each; 0 = scalar rows) at row `start`.
void append_rows(hid_t d, hsize_t start, hsize_t n, hsize_t width, hid_t mem_type, const void* buf,
                 const std::string& where) {
  if (n == 0) return;
  const int rank = width == 0 ? 1 : 2;
  hsize_t dims[2] = {start + n, width};
  hsize_t offset[2] = {start, 0}, count[2] = {n, width};
  bool ok = H5Dset_extent(d, dims) >= 0;
  Hid fs(ok ? H5Dget_space(d) : -1, H5Sclose);
  Hid ms(H5Screate_simple(rank, count, nullptr), H5Sclose);
  ok = ok && fs.ok() && ms.ok() &&
       H5Sselect_hyperslab(fs.get(), H5S_SELECT_SET, offset, nullptr, count, nullptr) >= 0 &&
       H5Dwrite(d, mem_type, ms.get(), fs.get(), H5P_DEFAULT, buf) >= 0;
  if (!ok) {
    std::ostringstream os;
    os << "cannot write rows " << start << ".." << start + n - 1 << " (disk full or file removed?)";
    fail(where, os.str());
  }
}

const char* profile_name(StreamProfile p) { return p == StreamProfile::kMinimal ? "minimal" : "full"; }

}  // namespace

std::vector<std::string> stream_columns() {
  std::vector<std::string> out;
  for (const auto& c : kColumns) out.emplace_back(c.name);
  return out;
}

std::vector<std::string> profile_columns(StreamProfile profile) {
  std::vector<std::string> out;
  const int n = profile == StreamProfile::kMinimal ? kNumMinimal : kNumCols;
  for (int c = 0; c < n; ++c) out.emplace_back(kColumns[c].name);
  return out;
}

struct Recorder::Impl {
  std::string path;
  RecorderOptions opt;
  const Engine* engine = nullptr;
  std::uint64_t grains = 0;
  bool on[kNumCols] = {};
  bool f32 = false;
  std::string profile;

  Hid file;
  Hid ds[kNumCols];
  Hid committed, index_row, index_time, kf_row, kf_time;
  std::vector<Hid> kf_scalars, kf_arrays;

  // Buffered rows [written, written + n).
  std::uint64_t cap = 0;
  std::uint64_t n = 0, trigger = 0;
  std::uint64_t written = 0, flushed = 0;
  std::vector<double> time;
  std::vector<std::uint8_t> kind, outcome, wall;
  std::vector<std::uint32_t> ci, cj;
  std::vector<double> real[kNumCols];
  std::vector<float> scratch;
  std::uint64_t next_index_row = 0, index_written = 0;
  std::vector<std::uint64_t> index_rows;
  std::vector<double> index_times;
  std::uint64_t keyframes = 0, last_keyframe_row = 0;

  double time_start = 0.0, time_end = 0.0, last_time = 0.0;
  std::uint64_t collisions_start = 0;
  std::uint64_t pairs = 0, walls = 0, reflections = 0, escapes = 0, injections = 0, rest_changes = 0;
  bool attached = false, closed = false;

  std::string where(const char* object) const { return path + ": " + object; }
  // Engine-state arrays the keyframes do not hold: the resting-grain ones in a
  // scene without resting grains (they are empty there).
  bool skips(const char* name) const { return rest_array(name) && !engine->scene().rest; }

  void create(const Engine& engine);
  void compute_trigger() {
    const std::uint64_t to_boundary = cap - written % cap;
    std::uint64_t t = to_boundary;
    if (opt.flush_every > 0) {
      const std::uint64_t next_flush = flushed + opt.flush_every;
      t = std::min(t, next_flush > written ? next_flush - written : 1);
    }
    trigger = t;
  }

  // Row bookkeeping shared by every kind; returns the buffer slot.
  std::uint64_t begin_row(double t, EventKind k, std::uint32_t i, std::uint32_t j) {
    const std::uint64_t s = n;
    time[s] = t;
    last_time = t;
    kind[s] = static_cast<std::uint8_t>(k);
    ci[s] = i;
    cj[s] = j;
    outcome[s] = 0;
    if (on[kWall]) wall[s] = 0;
    if (written + s == next_index_row) {
      index_rows.push_back(next_index_row);
      index_times.push_back(t);
      next_index_row += opt.index_every;
    }
    return s;
  }
  void put(int c, std::uint64_t s, Vec2 v) {
    if (on[c]) {
      real[c][2 * s] = v.x;
      real[c][2 * s + 1] = v.y;
    }
  }
  void put(int c, std::uint64_t s, double v) {
    if (on[c]) real[c][s] = v;
  }
  void end_row() {
    if (++n == trigger) write_buffer();
  }

  void write_buffer();
  void flush_file();
  void write_keyframe();
  void close();
};

void Recorder::Impl::create(const Engine& e) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  engine = &e;
  grains = e.grains();
  if (opt.compression < 0 || opt.compression > 9) {
    fail(path, "compression level " + std::to_string(opt.compression) + " is not in 0..9");
  }
  if (opt.chunk_rows == 0 || opt.index_every == 0) fail(path, "chunk_rows and index_every must be > 0");
  for (int c = 0; c < (opt.profile == StreamProfile::kMinimal ? kNumMinimal : kNumCols); ++c) on[c] = true;
  bool extra = false;
  for (const std::string& name : opt.columns) {
    const int c = column_index(name);
    if (c < 0) {
      std::string all;
      for (const auto& spec : kColumns) all += std::string(all.empty() ? "" : ", ") + spec.name;
      fail(path, "no column named '" + name + "' (columns: " + all + ")");
    }
    extra = extra || !on[c];
    on[c] = true;
  }
  profile = extra ? "custom" : profile_name(opt.profile);
  f32 = opt.precision == StreamPrecision::kFloat32;
  // A chunk that holds flushed rows is never written again (a checksummed or
  // compressed chunk rewritten when a kill strikes would lose them): flushes
  // fall on chunk boundaries, so chunks are no longer than the flush interval
  // and the interval is a whole number of chunks.
  if (opt.flush_every > 0) {
    opt.chunk_rows = std::min(opt.chunk_rows, opt.flush_every);
    opt.flush_every = (opt.flush_every + opt.chunk_rows - 1) / opt.chunk_rows * opt.chunk_rows;
  }
  cap = opt.chunk_rows;
  time.resize(cap);
  kind.resize(cap);
  outcome.resize(cap);
  ci.resize(cap);
  cj.resize(cap);
  if (on[kWall]) wall.resize(cap);
  for (int c = 0; c < kNumCols; ++c) {
    if (on[c] && kColumns[c].type == Type::kReal) real[c].resize(cap * static_cast<std::size_t>(kColumns[c].comps));
  }
  if (f32) scratch.resize(2 * cap);

  Hid fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (!fapl.ok() || H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_LATEST, H5F_LIBVER_LATEST) < 0) {
    fail(path, "cannot set up the file access properties");
  }
  file = Hid(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose);
  if (!file.ok()) fail(path, "cannot create the stream file (directory missing or not writable?)");
  const hid_t root = file.get();

  // --- H5MD metadata
  {
    const std::string w = where("/h5md");
    Hid h5md = as_stream_error([&] { return detail::write_h5md(root, opt.author, w); });
    Hid modules = make_group(h5md.get(), "modules", w);
    Hid mod = make_group(modules.get(), kModule, w);
    const int version[2] = {kVersionMajor, kVersionMinor};
    attr_int2(mod.get(), "version", version, w);
    detail::write_attr_string(mod.get(), "description",
                              "event stream of an event-driven hard-disk simulation: /scene, /initial, /events, "
                              "/index, /keyframes (docs/format.md)",
                              w);
    detail::write_attr_string(mod.get(), "length_unit", "mean grain radius", w);
    detail::write_attr_string(mod.get(), "mass_unit", "grain mass", w);
    detail::write_attr_string(mod.get(), "time_unit", "sqrt(length_unit / |gravity|) (the scene's time unit)", w);
  }

  // --- the scene and the initial state
  {
    const std::string w = where("/scene");
    Hid sg = make_group(root, "scene", w);
    as_stream_error([&] { detail::write_scene_attrs(sg.get(), engine->scene(), w); });
  }
  {
    const std::string w = where("/initial");
    Hid ig = make_group(root, "initial", w);
    const Snapshot s = engine->snapshot();
    time_start = time_end = s.time;
    collisions_start = engine->counters().collisions;
    detail::write_attr_double(ig.get(), "time", s.time, w);
    detail::write_attr_u64(ig.get(), "collisions", engine->counters().collisions, w);
    detail::write_attr_u64(ig.get(), "events", engine->counters().events, w);
    detail::write_attr_u64(ig.get(), "grains", grains, w);
    std::vector<std::uint32_t> ids(grains);
    for (std::uint32_t k = 0; k < grains; ++k) ids[k] = k;
    std::vector<double> r, v;
    for (std::size_t k = 0; k < grains; ++k) {
      r.insert(r.end(), {s.r[k].x, s.r[k].y});
      v.insert(v.end(), {s.v[k].x, s.v[k].y});
    }
    small_dataset(ig.get(), "id", H5T_STD_U32LE, H5T_NATIVE_UINT32, ids, 1, w);
    small_dataset(ig.get(), "position", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, r, 2, w);
    small_dataset(ig.get(), "velocity", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v, 2, w);
    small_dataset(ig.get(), "radius", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, s.radius, 1, w);
    small_dataset(ig.get(), "mass", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, s.mass, 1, w);
    write_asleep(ig.get(), s, w);
    const std::string we = where("/initial/engine");
    Hid eg = make_group(ig.get(), "engine", we);
    as_stream_error([&] { detail::write_engine_group(eg.get(), engine->capture_state(), we); });
  }

  // --- the event columns
  {
    const std::string w = where("/events");
    Hid eg = make_group(root, "events", w);
    std::string cols;
    for (int c = 0; c < kNumCols; ++c) {
      if (!on[c]) continue;
      cols += std::string(cols.empty() ? "" : ",") + kColumns[c].name;
      const ColumnSpec& spec = kColumns[c];
      hid_t ft = H5T_IEEE_F64LE;
      if (spec.type == Type::kU8) ft = H5T_STD_U8LE;
      if (spec.type == Type::kU32) ft = H5T_STD_U32LE;
      if (spec.type == Type::kReal && f32) ft = H5T_IEEE_F32LE;
      const std::string wc = path + ": /events/" + spec.name;
      const bool integer = spec.type == Type::kU8 || spec.type == Type::kU32;
      ds[c] =
          extendible(eg.get(), spec.name, ft, spec.comps == 2 ? 2 : 0, cap, opt.compression, opt.checksum, wc, integer);
      detail::write_attr_string(ds[c].get(), "unit", spec.unit, wc);
      detail::write_attr_string(ds[c].get(), "kinds", spec.kinds, wc);
      detail::write_attr_string(ds[c].get(), "description", spec.description, wc);
    }
    detail::write_attr_string(eg.get(), "columns", cols, w);
    detail::write_attr_string(eg.get(), "profile", profile, w);
    detail::write_attr_string(eg.get(), "precision", f32 ? "float32" : "float64", w);
    detail::write_attr_string(eg.get(), "kinds", "0 pair, 1 wall, 2 sieve, 3 injection, 4 rest", w);
    detail::write_attr_u64(eg.get(), "grains", grains, w);
    detail::write_attr_u64(eg.get(), "compression", static_cast<std::uint64_t>(opt.compression), w);
    detail::write_attr_u64(eg.get(), "checksum", opt.checksum ? 1 : 0, w);
    detail::write_attr_u64(eg.get(), "chunk_rows", cap, w);
    detail::write_attr_u64(eg.get(), "flush_every", opt.flush_every, w);
    detail::write_attr_u64(eg.get(), "index_every", opt.index_every, w);
    detail::write_attr_u64(eg.get(), "keyframe_every", opt.keyframe_every, w);
    detail::write_attr_u64(eg.get(), "complete", 0, w);
    const std::vector<std::uint64_t> zero = {0, 0, 0};
    small_dataset(eg.get(), "committed", H5T_STD_U64LE, H5T_NATIVE_UINT64, zero, 1, path + ": " + kCommitted);
    committed = Hid(H5Dopen2(eg.get(), "committed", H5P_DEFAULT), H5Dclose);
    if (!committed.ok()) fail(path, std::string(kCommitted) + ": cannot open");
    detail::write_attr_string(committed.get(), "description",
                              "rows, index entries and keyframes that were flushed to disk: read no further", w);
  }

  // --- the index and the keyframes
  {
    const std::string w = where("/index");
    Hid ig = make_group(root, "index", w);
    detail::write_attr_u64(ig.get(), "every", opt.index_every, w);
    index_row = extendible(ig.get(), "row", H5T_STD_U64LE, 0, 1024, 0, false, w);
    index_time = extendible(ig.get(), "time", H5T_IEEE_F64LE, 0, 1024, 0, false, w);
    detail::write_attr_string(index_time.get(), "unit", "time", w);
  }
  {
    const std::string w = where("/keyframes");
    Hid kg = make_group(root, "keyframes", w);
    detail::write_attr_u64(kg.get(), "every", opt.keyframe_every, w);
    kf_row = extendible(kg.get(), "row", H5T_STD_U64LE, 0, 64, 0, false, w);
    kf_time = extendible(kg.get(), "time", H5T_IEEE_F64LE, 0, 64, 0, false, w);
    detail::write_attr_string(kf_time.get(), "unit", "time", w);
    Hid eg = make_group(kg.get(), "engine", w);
    const StateSizes z = state_sizes(engine->scene(), grains);
    EngineState probe;
    visit_scalars(probe, [&](const char* name, auto& v) {
      const bool dbl = std::is_same_v<std::decay_t<decltype(v)>, double>;
      kf_scalars.push_back(extendible(eg.get(), name, dbl ? H5T_IEEE_F64LE : H5T_STD_U64LE, 0, 64, 0, false, w));
    });
    visit_arrays(probe, [&](const char* name, auto& v) {
      if (skips(name)) return;
      using T = typename std::decay_t<decltype(v)>::value_type;
      const hid_t ft = std::is_same_v<T, double>          ? H5T_IEEE_F64LE
                       : std::is_same_v<T, std::uint64_t> ? H5T_STD_U64LE
                                                          : H5T_STD_U32LE;
      // Written once per keyframe_every rows: always deflated (cheap at that rate).
      kf_arrays.push_back(extendible(eg.get(), name, ft, z.of(name), 1, std::max(opt.compression, 1), opt.checksum, w));
    });
  }

  if (H5Fstart_swmr_write(root) < 0) fail(path, "cannot start SWMR writing (file system without POSIX semantics?)");
  compute_trigger();
}

void Recorder::Impl::write_buffer() {
  const detail::Silence quiet;  // errors are reported by us, in one line
  if (n > 0) {
    for (int c = 0; c < kNumCols; ++c) {
      if (!on[c]) continue;
      const ColumnSpec& spec = kColumns[c];
      const std::string w = path + ": /events/" + spec.name;
      const hid_t d = ds[c].get();
      const hsize_t width = spec.comps == 2 ? 2 : 0;
      switch (c) {
        case kTime:
          append_rows(d, written, n, 0, H5T_NATIVE_DOUBLE, time.data(), w);
          break;
        case kKind:
          append_rows(d, written, n, 0, H5T_NATIVE_UINT8, kind.data(), w);
          break;
        case kI:
          append_rows(d, written, n, 0, H5T_NATIVE_UINT32, ci.data(), w);
          break;
        case kJ:
          append_rows(d, written, n, 0, H5T_NATIVE_UINT32, cj.data(), w);
          break;
        case kOutcome:
          append_rows(d, written, n, 0, H5T_NATIVE_UINT8, outcome.data(), w);
          break;
        case kWall:
          append_rows(d, written, n, 0, H5T_NATIVE_UINT8, wall.data(), w);
          break;
        default:
          if (f32) {
            const std::size_t m = n * static_cast<std::size_t>(spec.comps);
            for (std::size_t k = 0; k < m; ++k) scratch[k] = static_cast<float>(real[c][k]);
            append_rows(d, written, n, width, H5T_NATIVE_FLOAT, scratch.data(), w);
          } else {
            append_rows(d, written, n, width, H5T_NATIVE_DOUBLE, real[c].data(), w);
          }
      }
    }
    written += n;
    n = 0;
  }
  if (!index_rows.empty()) {
    append_rows(index_row.get(), index_written, index_rows.size(), 0, H5T_NATIVE_UINT64, index_rows.data(),
                where("/index/row"));
    append_rows(index_time.get(), index_written, index_times.size(), 0, H5T_NATIVE_DOUBLE, index_times.data(),
                where("/index/time"));
    index_written += index_rows.size();
    index_rows.clear();
    index_times.clear();
  }
  if (opt.flush_every > 0 && written >= flushed + opt.flush_every) flush_file();
  compute_trigger();
}

void Recorder::Impl::flush_file() {
  const detail::Silence quiet;  // errors are reported by us, in one line
  if (H5Fflush(file.get(), H5F_SCOPE_LOCAL) < 0) fail(path, "cannot flush the stream file");
  // Only rows that are on disk are declared: a reader reads no further.
  const std::uint64_t c[3] = {written, index_written, keyframes};
  if (H5Dwrite(committed.get(), H5T_NATIVE_UINT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, c) < 0 ||
      H5Dflush(committed.get()) < 0) {
    fail(path, std::string(kCommitted) + ": cannot write");
  }
  flushed = written;
}

void Recorder::Impl::write_keyframe() {
  const detail::Silence quiet;  // errors are reported by us, in one line
  const EngineState st = engine->capture_state();
  const std::uint64_t row = written + n;
  const double t = engine->time();
  const std::string w = where("/keyframes");
  append_rows(kf_row.get(), keyframes, 1, 0, H5T_NATIVE_UINT64, &row, w);
  append_rows(kf_time.get(), keyframes, 1, 0, H5T_NATIVE_DOUBLE, &t, w);
  std::size_t k = 0;
  visit_scalars(st, [&](const char* name, const auto& v) {
    const bool dbl = std::is_same_v<std::decay_t<decltype(v)>, double>;
    append_rows(kf_scalars[k++].get(), keyframes, 1, 0, dbl ? H5T_NATIVE_DOUBLE : H5T_NATIVE_UINT64, &v,
                w + "/engine/" + name);
  });
  k = 0;
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (skips(name)) return;
    using T = typename std::decay_t<decltype(v)>::value_type;
    const hid_t mt = std::is_same_v<T, double>          ? H5T_NATIVE_DOUBLE
                     : std::is_same_v<T, std::uint64_t> ? H5T_NATIVE_UINT64
                                                        : H5T_NATIVE_UINT32;
    append_rows(kf_arrays[k++].get(), keyframes, 1, v.size(), mt, v.data(), w + "/engine/" + name);
  });
  ++keyframes;
  last_keyframe_row = row;
}

void Recorder::Impl::close() {
  const detail::Silence quiet;  // errors are reported by us, in one line
  if (closed) return;
  closed = true;
  write_buffer();
  flush_file();
  for (auto& d : ds) d.reset();
  committed.reset();
  index_row.reset();
  index_time.reset();
  kf_row.reset();
  kf_time.reset();
  kf_scalars.clear();
  kf_arrays.clear();
  file.reset();
  // Out of SWMR mode: reopen and record the totals.
  Hid fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
  Hid f(H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl.get()), H5Fclose);
  if (!f.ok()) fail(path, "cannot reopen the stream to record its totals");
  Hid eg(H5Gopen2(f.get(), "events", H5P_DEFAULT), H5Gclose);
  if (!eg.ok()) fail(path, "/events: cannot open");
  const std::string w = where("/events");
  if (H5Adelete(eg.get(), "complete") < 0) fail(w, "cannot update attribute complete");
  detail::write_attr_u64(eg.get(), "rows", written, w);
  // The end of the last run() call; no earlier than the last event (a run
  // that ended in an exception has no run end).
  detail::write_attr_double(eg.get(), "time_end", written > 0 ? std::max(time_end, last_time) : time_end, w);
  detail::write_attr_u64(eg.get(), "collisions_end", collisions_start + pairs, w);
  detail::write_attr_u64(eg.get(), "pairs", pairs, w);
  detail::write_attr_u64(eg.get(), "walls", walls, w);
  detail::write_attr_u64(eg.get(), "sieve_reflections", reflections, w);
  detail::write_attr_u64(eg.get(), "sieve_escapes", escapes, w);
  detail::write_attr_u64(eg.get(), "injections", injections, w);
  detail::write_attr_u64(eg.get(), "rest_changes", rest_changes, w);
  detail::write_attr_u64(eg.get(), "complete", 1, w);
}

// ---------------------------------------------------------------------------

Recorder::Recorder(const std::string& path, const Engine& engine, const RecorderOptions& options)
    : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->opt = options;
  impl_->create(engine);
}

Recorder::~Recorder() {
  try {
    close();
  } catch (...) {  // NOLINT(bugprone-empty-catch): a destructor cannot report; close() does
  }
}

std::uint32_t Recorder::wants() const {
  return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents | kRestEvents;
}

void Recorder::on_attach(const Scene& /*scene*/, const Sample& state) {
  Impl& m = *impl_;
  if (m.attached) fail(m.path, "the recorder is attached twice");
  if (state.time != m.time_start || state.collisions != m.collisions_start || state.r.size() != m.grains) {
    fail(m.path, "the recorder must be attached to the engine it was constructed with, before that engine runs");
  }
  m.attached = true;
}

void Recorder::on_pair(const PairCollision& e) {
  Impl& m = *impl_;
  const std::uint64_t s = m.begin_row(e.time, EventKind::kPair, e.i, e.j);
  m.put(kR1, s, e.r1);
  m.put(kR2, s, e.r2);
  m.put(kV1b, s, e.v1_before);
  m.put(kV2b, s, e.v2_before);
  m.put(kV1a, s, e.v1_after);
  m.put(kV2a, s, e.v2_after);
  m.put(kQ, s, e.q);
  m.put(kDistance, s, e.distance);
  m.put(kRestitution, s, e.restitution);
  m.put(kEnergyLost, s, e.energy_lost);
  ++m.pairs;
  m.end_row();
}

void Recorder::on_wall(const WallCollision& e) {
  Impl& m = *impl_;
  const std::uint64_t s = m.begin_row(e.time, EventKind::kWall, e.id, 0);
  if (m.on[kWall]) m.wall[s] = static_cast<std::uint8_t>(e.wall);
  const Vec2 nan{kNaN, kNaN};
  m.put(kR1, s, e.r);
  m.put(kR2, s, nan);
  m.put(kV1b, s, e.v_before);
  m.put(kV2b, s, nan);
  m.put(kV1a, s, e.v_after);
  m.put(kV2a, s, nan);
  m.put(kQ, s, nan);
  m.put(kDistance, s, kNaN);
  m.put(kRestitution, s, e.restitution_t);
  m.put(kEnergyLost, s, kNaN);
  ++m.walls;
  m.end_row();
}

void Recorder::on_sieve(const SieveEvent& e) {
  Impl& m = *impl_;
  const std::uint64_t s = m.begin_row(e.time, EventKind::kSieve, e.id, 0);
  m.outcome[s] = static_cast<std::uint8_t>(e.outcome);
  const Vec2 nan{kNaN, kNaN};
  m.put(kR1, s, e.r);
  m.put(kR2, s, nan);
  m.put(kV1b, s, e.v_before);
  m.put(kV2b, s, nan);
  m.put(kV1a, s, e.v_after);
  m.put(kV2a, s, nan);
  m.put(kQ, s, nan);
  m.put(kDistance, s, kNaN);
  m.put(kRestitution, s, kNaN);
  m.put(kEnergyLost, s, kNaN);
  if (e.outcome == SieveOutcome::kReflected) {
    ++m.reflections;
  } else {
    ++m.escapes;
  }
  m.end_row();
}

void Recorder::on_injection(const Injection& e) {
  Impl& m = *impl_;
  const std::uint64_t s = m.begin_row(e.time, EventKind::kInjection, e.id, e.attempts);
  const Vec2 nan{kNaN, kNaN};
  m.put(kR1, s, e.r);
  m.put(kR2, s, nan);
  m.put(kV1b, s, nan);
  m.put(kV2b, s, nan);
  m.put(kV1a, s, e.v);
  m.put(kV2a, s, nan);
  m.put(kQ, s, nan);
  m.put(kDistance, s, e.radius);
  m.put(kRestitution, s, kNaN);
  m.put(kEnergyLost, s, kNaN);
  ++m.injections;
  m.end_row();
}

void Recorder::on_rest(const RestChange& e) {
  Impl& m = *impl_;
  const std::uint64_t s = m.begin_row(e.time, EventKind::kRest, e.id, 0);
  m.outcome[s] = e.asleep ? 1 : 0;
  const Vec2 nan{kNaN, kNaN};
  m.put(kR1, s, e.r);
  m.put(kR2, s, nan);
  m.put(kV1b, s, e.v_before);
  m.put(kV2b, s, nan);
  m.put(kV1a, s, Vec2{});
  m.put(kV2a, s, nan);
  m.put(kQ, s, nan);
  m.put(kDistance, s, kNaN);
  m.put(kRestitution, s, kNaN);
  m.put(kEnergyLost, s, kNaN);
  ++m.rest_changes;
  m.end_row();
}

void Recorder::on_run_end(double time) {
  Impl& m = *impl_;
  if (m.closed) return;
  m.time_end = time;
  const std::uint64_t rows = m.written + m.n;
  if (m.opt.keyframe_every > 0 && rows > m.last_keyframe_row && rows - m.last_keyframe_row >= m.opt.keyframe_every) {
    m.write_keyframe();
  }
}

void Recorder::close() { impl_->close(); }

const std::string& Recorder::path() const { return impl_->path; }
std::uint64_t Recorder::rows() const { return impl_->written + impl_->n; }

std::vector<std::string> Recorder::columns() const {
  std::vector<std::string> out;
  for (int c = 0; c < kNumCols; ++c) {
    if (impl_->on[c]) out.emplace_back(kColumns[c].name);
  }
  return out;
}

}  // namespace granular
