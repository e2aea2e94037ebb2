// granular — StreamReader: opens, checks and replays an event stream
// (docs/format.md).
//
// Two ways to replay:
// - from the columns (the fast path): rows are read a block at a time and
//   dispatched as records; samples are reconstructed from the trajectory, each
//   grain's last (time, position, velocity) extrapolated under gravity (equal
//   to the engine's samples to rounding, see docs/format.md);
// - by re-simulation: the engine is restored from the stored state (the
//   initial one or the latest keyframe before the range) and run again; every
//   event it produces is checked against the stream's time, kind, ids and
//   outcome. The engine is deterministic, so records and samples are
//   bit-identical to the ones the recorded run delivered.
#include <hdf5.h>
#include <zlib.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "engine_group.hpp"
#include "granular/stream.hpp"
#include "stream_format.hpp"

namespace granular {

using namespace detail::stream;  // NOLINT(google-build-using-namespace): the format's names

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

[[noreturn]] void fail(const std::string& where, const std::string& what) { throw StreamError(where + ": " + what); }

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

std::string fmt_rows(std::uint64_t a, std::uint64_t b) {  // rows [a, b)
  std::ostringstream os;
  os << "rows " << a << ".." << (b > a ? b - 1 : a);
  return os.str();
}

std::string fmt_time(double t) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", t);
  return buf;
}

const char* kind_name(std::uint8_t k) {
  switch (k) {
    case 0: return "pair";
    case 1: return "wall";
    case 2: return "sieve";
    case 3: return "injection";
    default: return "unknown kind";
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
  void count_pair() { ++collisions_; }
  std::uint64_t collisions() const { return collisions_; }
  Sample at(double T) {
    const std::size_t n = t_.size();
    for (std::size_t k = 0; k < n; ++k) {
      const double dt = T - t_[k];
      Vec2 r{r_[k].x + (v_[k].x + 0.5 * g_.x * dt) * dt, r_[k].y + (v_[k].y + 0.5 * g_.y * dt) * dt};
      if (periodic_) {
        r.x -= W_ * std::floor((r.x - x0_) / W_);
        r.y -= H_ * std::floor(r.y / H_);
      }
      sr_[k] = r;
      sv_[k] = {v_[k].x + g_.x * dt, v_[k].y + g_.y * dt};
    }
    return {T, collisions_, sr_, sv_, radius_, mass_};
  }

 private:
  Vec2 g_;
  bool periodic_ = false;
  double W_ = 1, H_ = 1, x0_ = 0;
  std::vector<double> t_;
  std::vector<Vec2> r_, v_;
  std::vector<double> radius_, mass_;
  std::vector<Vec2> sr_, sv_;
  std::uint64_t collisions_ = 0;
};

// Fletcher-32 as HDF5 computes it (H5_checksum_fletcher32: big-endian 16-bit
// words w, sum1 += w, sum2 += sum1, both reduced modulo 65535), compared with
// the stored value. Over a block of n words starting with sums (a, b):
// a += sum w_k, b += n a + sum (n - k) w_k. With SSE2, eight words per vector
// in 32-bit lanes l: S_l = sum_v w_vl, Q_l = sum_v S_l(after v), and then
// sum (n - k) w_k = sum_l (8 Q_l - l S_l); blocks of 256 vectors keep Q in 32 bits.
bool fletcher32_matches(const unsigned char* p, std::size_t len, std::uint32_t stored) {
  const std::size_t words = len / 2;
  std::uint64_t a = 0, b = 0;
  std::size_t k = 0;
#if defined(__SSE2__)
  constexpr std::size_t kVectors = 256;
  while (words - k >= 8 * kVectors) {
    __m128i s_lo = _mm_setzero_si128(), s_hi = _mm_setzero_si128();
    __m128i q_lo = _mm_setzero_si128(), q_hi = _mm_setzero_si128();
    const __m128i zero = _mm_setzero_si128();
    for (std::size_t v = 0; v < kVectors; ++v) {
      __m128i x = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + 2 * (k + 8 * v)));
      x = _mm_or_si128(_mm_slli_epi16(x, 8), _mm_srli_epi16(x, 8));  // big-endian words
      s_lo = _mm_add_epi32(s_lo, _mm_unpacklo_epi16(x, zero));       // lanes 0..3
      s_hi = _mm_add_epi32(s_hi, _mm_unpackhi_epi16(x, zero));       // lanes 4..7
      q_lo = _mm_add_epi32(q_lo, s_lo);
      q_hi = _mm_add_epi32(q_hi, s_hi);
    }
    alignas(16) std::uint32_t S[8], Q[8];
    _mm_store_si128(reinterpret_cast<__m128i*>(S), s_lo);
    _mm_store_si128(reinterpret_cast<__m128i*>(S + 4), s_hi);
    _mm_store_si128(reinterpret_cast<__m128i*>(Q), q_lo);
    _mm_store_si128(reinterpret_cast<__m128i*>(Q + 4), q_hi);
    std::uint64_t sum = 0, weighted = 0;
    for (int l = 0; l < 8; ++l) {
      sum += S[l];
      weighted += 8 * static_cast<std::uint64_t>(Q[l]) - static_cast<std::uint64_t>(l) * S[l];
    }
    b = (b + (8 * kVectors) * a + weighted) % 65535;
    a = (a + sum) % 65535;
    k += 8 * kVectors;
  }
#endif
  for (std::size_t since = 0; k < words; ++k) {
    a += (static_cast<std::uint64_t>(p[2 * k]) << 8) | p[2 * k + 1];
    b += a;
    if (++since == 65536) {
      a %= 65535;
      b %= 65535;
      since = 0;
    }
  }
  if (len & 1) {
    a += static_cast<std::uint64_t>(p[len - 1]) << 8;
    b += a;
  }
  return (stored & 0xffffu) % 65535 == a % 65535 && (stored >> 16) % 65535 == b % 65535;
}

// The inverse of HDF5's shuffle filter (H5Z__filter_shuffle).
void unshuffle(const unsigned char* src, unsigned char* dst, std::size_t n, std::size_t size) {
  const std::size_t m = size > 0 ? n / size : 0;
  if (size <= 1 || m <= 1) {
    std::memcpy(dst, src, n);
    return;
  }
  for (std::size_t b = 0; b < size; ++b) {
    const unsigned char* s = src + b * m;
    for (std::size_t j = 0; j < m; ++j) dst[j * size + b] = s[j];
  }
  std::memcpy(dst + m * size, src + m * size, n - m * size);
}

struct Lists {
  std::vector<Observer*> all, pair, wall, sieve, inj, sample;
  explicit Lists(const std::vector<Observer*>& obs) {
    for (Observer* o : obs) {
      if (o == nullptr) throw std::invalid_argument("StreamReader::replay: observer is null");
      all.push_back(o);
      const std::uint32_t w = o->wants();
      if (w & kPairEvents) pair.push_back(o);
      if (w & kWallEvents) wall.push_back(o);
      if (w & kSieveEvents) sieve.push_back(o);
      if (w & kInjectionEvents) inj.push_back(o);
      if (w & kSampleEvents) sample.push_back(o);
    }
  }
};

}  // namespace

const char* replay_mode_name(ReplayMode mode) {
  switch (mode) {
    case ReplayMode::kAuto: return "auto";
    case ReplayMode::kColumns: return "columns";
    case ReplayMode::kResimulate: return "resimulate";
  }
  return "unknown";
}

struct StreamReader::Impl {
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
    std::size_t elem = 0, width = 1;    // bytes per stored value, values per row
    std::uint64_t cached = std::numeric_limits<std::uint64_t>::max();
    std::vector<unsigned char> chunk;   // the decoded chunk `cached`
  };
  mutable Direct direct[kNumCols];
  mutable std::vector<unsigned char> raw_buf, tmp_buf;
  void setup_direct(int c);
  void decode_chunk(int c, std::uint64_t k) const;

  std::string where(const std::string& object) const { return path + ": " + object; }

  void open();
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
    return t >= prev_time && t <= time_limit() && kind <= 3 && b.i[k] < info.grains &&
           (kind != 0 || (b.j[k] < info.grains && b.j[k] != b.i[k])) && (kind != 2 || b.outcome[k] <= 1) &&
           (kind != 1 || b.wall.empty() || b.wall[k] <= 3);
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

hid_t StreamReader::Impl::group(const char* name) const {
  if (H5Lexists(file.get(), name, H5P_DEFAULT) <= 0) fail(where(std::string("/") + name), "group missing");
  const hid_t g = H5Gopen2(file.get(), name, H5P_DEFAULT);
  if (g < 0) fail(where(std::string("/") + name), "cannot open group");
  return g;
}

void StreamReader::Impl::open() {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) fail(path, "cannot open (no such file)");
  if (std::filesystem::is_directory(path, ec)) fail(path, "cannot open (a directory, not a stream file)");
  const htri_t is_h5 = H5Fis_hdf5(path.c_str());
  if (is_h5 == 0) fail(path, "not an HDF5 file");
  hid_t f = is_h5 > 0 ? H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT) : -1;
  // A stream still being written, or whose writer was killed, is marked as
  // open for SWMR writing: it opens in SWMR-read mode.
  // HDF5 retries a metadata read whose checksum fails up to 100 times in
  // SWMR-read mode, sleeping with a growing back-off: a file with a damaged or
  // still-flagged superblock held `granular info` for minutes. A few retries
  // cover a torn read of a live writer's metadata.
  if (f < 0 && is_h5 > 0) {
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    if (fapl >= 0 && H5Pset_metadata_read_attempts(fapl, 4) >= 0) {
      f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl);
    }
    if (fapl >= 0) H5Pclose(fapl);
  }
  if (f < 0) fail(path, "cannot open (truncated or corrupt HDF5 file)");
  file = Hid(f, H5Fclose);
  xfer_unchecked = Hid(H5Pcreate(H5P_DATASET_XFER), H5Pclose);
  if (!xfer_unchecked.ok() || H5Pset_edc_check(xfer_unchecked.get(), H5Z_DISABLE_EDC) < 0) {
    fail(path, "cannot set up the transfer properties");
  }
  info.path = path;
  info.file_bytes = std::filesystem::file_size(path, ec);

  // --- what kind of file
  if (detail::has_attr(f, "format")) {
    const std::string format = as_stream_error([&] { return detail::read_attr_string(f, "format", path); });
    if (format == "granular-checkpoint") {
      fail(path, "not a granular stream (it is a granular checkpoint: granular run --resume reads it)");
    }
  }
  if (H5Lexists(f, "h5md", H5P_DEFAULT) <= 0) fail(path, "not a granular stream (no /h5md group: an HDF5 file of another kind)");
  if (H5Lexists(f, "h5md/creator", H5P_DEFAULT) <= 0) fail(path, "not a granular stream (no /h5md/creator)");
  {
    Hid creator(H5Gopen2(f, "h5md/creator", H5P_DEFAULT), H5Gclose);
    const std::string w = where("/h5md/creator");
    const std::string name = as_stream_error([&] { return detail::read_attr_string(creator.get(), "name", w); });
    if (name != kCreatorName) fail(path, "not a granular stream (h5md/creator name is '" + name + "', not 'granular')");
    const std::string version = as_stream_error([&] { return detail::read_attr_string(creator.get(), "version", w); });
    info.creator = name + " " + version;
  }
  if (H5Lexists(f, "h5md/author", H5P_DEFAULT) > 0) {
    Hid author(H5Gopen2(f, "h5md/author", H5P_DEFAULT), H5Gclose);
    if (detail::has_attr(author.get(), "name")) {
      info.author = as_stream_error([&] { return detail::read_attr_string(author.get(), "name", where("/h5md/author")); });
    }
  }
  const std::string module = std::string("h5md/modules/") + kModule;
  if (H5Lexists(f, "h5md/modules", H5P_DEFAULT) <= 0 || H5Lexists(f, module.c_str(), H5P_DEFAULT) <= 0) {
    fail(path, "not a granular stream (/" + module + " missing: an H5MD file of another kind)");
  }
  {
    Hid mod(H5Gopen2(f, module.c_str(), H5P_DEFAULT), H5Gclose);
    const std::string w = where("/" + module);
    if (!detail::has_attr(mod.get(), "version")) fail(w, "attribute version missing");
    Hid a(H5Aopen(mod.get(), "version", H5P_DEFAULT), H5Aclose);
    Hid sp(H5Aget_space(a.get()), H5Sclose);
    int v[2] = {0, 0};
    if (!a.ok() || H5Sget_simple_extent_npoints(sp.get()) != 2 || H5Aread(a.get(), H5T_NATIVE_INT, v) < 0) {
      fail(w, "attribute version is not two integers");
    }
    info.version_major = v[0];
    info.version_minor = v[1];
    if (v[0] != kVersionMajor) {
      fail(w, "format version " + std::to_string(v[0]) + "." + std::to_string(v[1]) + " not supported (this build reads " +
                  std::to_string(kVersionMajor) + ".x)");
    }
  }

  // --- the scene and the initial state
  {
    Hid sg(group("scene"), H5Gclose);
    info.scene = as_stream_error([&] { return detail::read_scene_attrs(sg.get(), where("/scene")); });
  }
  {
    Hid ig(group("initial"), H5Gclose);
    const std::string w = where("/initial");
    as_stream_error([&] {
      info.time_start = detail::read_attr_double(ig.get(), "time", w);
      info.collisions_start = detail::read_attr_u64(ig.get(), "collisions", w);
      info.grains = detail::read_attr_u64(ig.get(), "grains", w);
    });
    const std::size_t n = info.grains;
    initial.time = info.time_start;
    initial.collisions = info.collisions_start;
    auto read = [&](const char* name, int comps, void* buf) {
      const std::string wd = where(std::string("/initial/") + name);
      if (H5Lexists(ig.get(), name, H5P_DEFAULT) <= 0) fail(wd, "dataset missing");
      Hid d(H5Dopen2(ig.get(), name, H5P_DEFAULT), H5Dclose);
      Hid sp(H5Dget_space(d.get()), H5Sclose);
      if (!d.ok() || H5Sget_simple_extent_npoints(sp.get()) != static_cast<hssize_t>(n * comps)) {
        fail(wd, "expected " + std::to_string(n * comps) + " values (grains = " + std::to_string(n) + ")");
      }
      if (n > 0 && H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) fail(wd, "cannot read");
    };
    initial.r.resize(n);
    initial.v.resize(n);
    initial.radius.resize(n);
    initial.mass.resize(n);
    read("position", 2, initial.r.data());
    read("velocity", 2, initial.v.data());
    read("radius", 1, initial.radius.data());
    read("mass", 1, initial.mass.data());
    if (H5Lexists(ig.get(), "engine", H5P_DEFAULT) <= 0) fail(where("/initial/engine"), "group missing");
  }

  // --- the event columns
  Hid eg(group("events"), H5Gclose);
  const std::string we = where("/events");
  std::string cols, precision;
  as_stream_error([&] {
    cols = detail::read_attr_string(eg.get(), "columns", we);
    info.profile = detail::read_attr_string(eg.get(), "profile", we);
    precision = detail::read_attr_string(eg.get(), "precision", we);
    info.compression = static_cast<int>(detail::read_attr_u64(eg.get(), "compression", we));
    info.checksum = detail::read_attr_u64(eg.get(), "checksum", we) != 0;
    info.chunk_rows = detail::read_attr_u64(eg.get(), "chunk_rows", we);
    info.flush_every = detail::read_attr_u64(eg.get(), "flush_every", we);
    info.index_every = detail::read_attr_u64(eg.get(), "index_every", we);
    info.keyframe_every = detail::read_attr_u64(eg.get(), "keyframe_every", we);
    info.complete = detail::has_attr(eg.get(), "complete") && detail::read_attr_u64(eg.get(), "complete", we) == 1;
  });
  if (precision != "float64" && precision != "float32") fail(we, "attribute precision is '" + precision + "'");
  info.precision = precision == "float32" ? StreamPrecision::kFloat32 : StreamPrecision::kFloat64;
  if (info.chunk_rows == 0) fail(we, "attribute chunk_rows is 0");
  block_rows = std::max<std::uint64_t>(info.chunk_rows, (65536 / info.chunk_rows) * info.chunk_rows);
  {
    std::stringstream in(cols);
    for (std::string name; std::getline(in, name, ',');) {
      const int c = column_index(name);
      if (c < 0) fail(we, "attribute columns names an unknown column '" + name + "'");
      on[c] = true;
    }
  }
  for (int c = 0; c < kNumMinimal; ++c) {
    if (!on[c]) fail(we, std::string("attribute columns lacks the required column ") + kColumns[c].name);
  }
  if (H5Lexists(eg.get(), "committed", H5P_DEFAULT) <= 0) fail(where(kCommitted), "dataset missing");
  std::uint64_t com[3] = {0, 0, 0};
  {
    Hid d(H5Dopen2(eg.get(), "committed", H5P_DEFAULT), H5Dclose);
    Hid sp(H5Dget_space(d.get()), H5Sclose);
    if (!d.ok() || H5Sget_simple_extent_npoints(sp.get()) != 3 ||
        H5Dread(d.get(), H5T_NATIVE_UINT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, com) < 0) {
      fail(where(kCommitted), "cannot read (expected 3 counts)");
    }
  }
  rows = com[0];
  bool all_f64 = true;
  for (int c = 0; c < kNumCols; ++c) {
    if (!on[c]) continue;
    const ColumnSpec& spec = kColumns[c];
    const std::string w = where(std::string("/events/") + spec.name);
    if (H5Lexists(eg.get(), spec.name, H5P_DEFAULT) <= 0) fail(w, "dataset missing");
    // Rows are read a block of whole chunks at a time, each chunk once: no
    // chunk cache, so that unfiltered chunks go straight into our buffers.
    Hid dapl(H5Pcreate(H5P_DATASET_ACCESS), H5Pclose);
    H5Pset_chunk_cache(dapl.get(), 0, 0, 1.0);
    ds[c] = Hid(H5Dopen2(eg.get(), spec.name, dapl.get()), H5Dclose);
    if (!ds[c].ok()) fail(w, "cannot open dataset");
    setup_direct(c);
    Hid t(H5Dget_type(ds[c].get()), H5Tclose);
    const H5T_class_t cls = H5Tget_class(t.get());
    const std::size_t size = H5Tget_size(t.get());
    std::string type;
    bool ok = false;
    switch (spec.type) {
      case Type::kF64: ok = cls == H5T_FLOAT && size == 8; type = "float64"; break;
      case Type::kU8: ok = cls == H5T_INTEGER && size == 1; type = "uint8"; break;
      case Type::kU32: ok = cls == H5T_INTEGER && size == 4; type = "uint32"; break;
      case Type::kReal:
        ok = cls == H5T_FLOAT && size == (info.precision == StreamPrecision::kFloat32 ? 4u : 8u);
        type = size == 4 ? "float32" : "float64";
        if (size != 8) all_f64 = false;
        break;
    }
    if (!ok) fail(w, "has the wrong type (expected " + std::string(spec.type == Type::kReal ? precision : type) + ")");
    Hid sp(H5Dget_space(ds[c].get()), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(sp.get());
    hsize_t dims[2] = {0, 0};
    if (rank >= 1 && rank <= 2) H5Sget_simple_extent_dims(sp.get(), dims, nullptr);
    const bool shape_ok = spec.comps == 2 ? (rank == 2 && dims[1] == 2) : rank == 1;
    if (!shape_ok) fail(w, spec.comps == 2 ? "expected shape (rows, 2)" : "expected shape (rows,)");
    if (dims[0] < rows) {
      fail(w, "holds " + std::to_string(dims[0]) + " rows, fewer than the " + std::to_string(rows) +
                  " committed (truncated or corrupt file)");
    }
    std::string unit;
    if (detail::has_attr(ds[c].get(), "unit")) unit = as_stream_error([&] { return detail::read_attr_string(ds[c].get(), "unit", w); });
    info.columns.push_back({spec.name, type, spec.comps, unit, H5Dget_storage_size(ds[c].get())});
    info.event_bytes += H5Dget_storage_size(ds[c].get());
  }
  info.events = rows;
  info.columns_complete = all_f64 && std::all_of(std::begin(on), std::end(on), [](bool b) { return b; });
  if (info.complete) {
    as_stream_error([&] {
      const std::uint64_t total = detail::read_attr_u64(eg.get(), "rows", we);
      if (total != rows) fail(we, "attribute rows = " + std::to_string(total) + " but committed rows = " + std::to_string(rows));
      info.time_end = detail::read_attr_double(eg.get(), "time_end", we);
      info.pairs = detail::read_attr_u64(eg.get(), "pairs", we);
      info.walls = detail::read_attr_u64(eg.get(), "walls", we);
      info.sieve_reflections = detail::read_attr_u64(eg.get(), "sieve_reflections", we);
      info.sieve_escapes = detail::read_attr_u64(eg.get(), "sieve_escapes", we);
      info.injections = detail::read_attr_u64(eg.get(), "injections", we);
    });
    info.counts_known = true;
  }

  // --- index and keyframes
  auto read_1d = [&](const char* name, std::uint64_t n, hid_t mt, void* buf) {
    const std::string w = where(name);
    if (H5Lexists(f, name, H5P_DEFAULT) <= 0) fail(w, "dataset missing");
    Hid d(H5Dopen2(f, name, H5P_DEFAULT), H5Dclose);
    Hid sp(H5Dget_space(d.get()), H5Sclose);
    if (!d.ok() || H5Sget_simple_extent_npoints(sp.get()) < static_cast<hssize_t>(n)) {
      fail(w, "holds fewer entries than the " + std::to_string(n) + " committed (truncated or corrupt file)");
    }
    if (n == 0) return;
    hsize_t offset[1] = {0}, count[1] = {n};
    Hid ms(H5Screate_simple(1, count, nullptr), H5Sclose);
    if (H5Sselect_hyperslab(sp.get(), H5S_SELECT_SET, offset, nullptr, count, nullptr) < 0 ||
        H5Dread(d.get(), mt, ms.get(), sp.get(), H5P_DEFAULT, buf) < 0) {
      fail(w, "cannot read (corrupt data)");
    }
  };
  index_rows.resize(com[1]);
  index_times.resize(com[1]);
  read_1d("/index/row", com[1], H5T_NATIVE_UINT64, index_rows.data());
  read_1d("/index/time", com[1], H5T_NATIVE_DOUBLE, index_times.data());
  kf_rows.resize(com[2]);
  kf_times.resize(com[2]);
  read_1d("/keyframes/row", com[2], H5T_NATIVE_UINT64, kf_rows.data());
  read_1d("/keyframes/time", com[2], H5T_NATIVE_DOUBLE, kf_times.data());
  for (std::size_t k = 0; k < index_rows.size(); ++k) {
    if (index_rows[k] >= rows || (k > 0 && index_rows[k] <= index_rows[k - 1])) {
      fail(where("/index/row"), "entry " + std::to_string(k) + " = " + std::to_string(index_rows[k]) +
                                    " is out of order or beyond the stream's " + std::to_string(rows) + " rows");
    }
  }
  for (std::size_t k = 0; k < kf_rows.size(); ++k) {
    if (kf_rows[k] > rows || (k > 0 && kf_rows[k] < kf_rows[k - 1]) || !(kf_times[k] >= info.time_start)) {
      fail(where("/keyframes/row"), "keyframe " + std::to_string(k) + " is out of order or beyond the stream");
    }
  }
  info.index_entries = index_rows.size();
  info.keyframes = kf_rows.size();
  if (!info.complete) {
    info.time_end = rows > 0 ? time_of(rows - 1) : info.time_start;
    if (!kf_times.empty()) info.time_end = std::max(info.time_end, kf_times.back());
  }
}

void StreamReader::Impl::setup_direct(int c) {
  Direct& d = direct[c];
  Hid dcpl(H5Dget_create_plist(ds[c].get()), H5Pclose);
  Hid t(H5Dget_type(ds[c].get()), H5Tclose);
  if (!dcpl.ok() || !t.ok()) return;
  const int nf = H5Pget_nfilters(dcpl.get());
  hsize_t chunk[2] = {0, 0};
  const int rank = H5Pget_chunk(dcpl.get(), 2, chunk);
  d.elem = H5Tget_size(t.get());
  d.width = kColumns[c].comps == 2 ? 2 : 1;
  bool ok = nf > 0 && rank >= 1 && chunk[0] == info.chunk_rows && H5Tget_order(t.get()) == H5T_ORDER_LE;
  for (int i = 0; ok && i < nf; ++i) {
    unsigned flags = 0, cd[8] = {}, config = 0;
    std::size_t ncd = 8;
    char name[64];
    const H5Z_filter_t id = H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &ncd, cd, sizeof name, name, &config);
    ok = id == H5Z_FILTER_SHUFFLE || id == H5Z_FILTER_DEFLATE || id == H5Z_FILTER_FLETCHER32;
    d.filters.push_back(id);
    d.shuffle_size.push_back(id == H5Z_FILTER_SHUFFLE && ncd > 0 ? cd[0] : d.elem);
  }
  d.on = ok;  // unfiltered columns (and anything unusual) go through H5Dread
}

void StreamReader::Impl::decode_chunk(int c, std::uint64_t k) const {
  Direct& d = direct[c];
  if (d.cached == k) return;
  d.cached = std::numeric_limits<std::uint64_t>::max();
  const std::uint64_t cr = info.chunk_rows;
  const std::size_t chunk_bytes = cr * d.width * d.elem;
  auto bad = [&] {
    fail(where(std::string("/events/") + kColumns[c].name),
         fmt_rows(k * cr, std::min((k + 1) * cr, rows)) + ": cannot read (corrupt data: checksum or decompression failed)");
  };
  hsize_t offset[2] = {k * cr, 0};
  hsize_t stored = 0;
  if (H5Dget_chunk_storage_size(ds[c].get(), offset, &stored) < 0 || stored == 0 || stored > 4 * chunk_bytes + 4096) bad();
  raw_buf.resize(stored);
  std::uint32_t mask = 0;
  if (H5Dread_chunk(ds[c].get(), H5P_DEFAULT, offset, &mask, raw_buf.data()) < 0) bad();
  std::vector<unsigned char>* cur = &raw_buf;
  std::size_t n = stored;
  auto other = [&]() -> std::vector<unsigned char>& { return cur == &raw_buf ? tmp_buf : raw_buf; };
  for (std::size_t i = d.filters.size(); i-- > 0;) {
    if (mask & (1u << i)) continue;  // not applied to this chunk
    switch (d.filters[i]) {
      case H5Z_FILTER_FLETCHER32: {
        if (n < 4) bad();
        n -= 4;
        const unsigned char* q = cur->data() + n;
        const std::uint32_t want = static_cast<std::uint32_t>(q[0]) | (static_cast<std::uint32_t>(q[1]) << 8) |
                                   (static_cast<std::uint32_t>(q[2]) << 16) | (static_cast<std::uint32_t>(q[3]) << 24);
        if (verify_edc && !fletcher32_matches(cur->data(), n, want)) bad();
        break;
      }
      case H5Z_FILTER_DEFLATE: {
        std::vector<unsigned char>& out = other();
        out.resize(chunk_bytes);
        uLongf got = static_cast<uLongf>(chunk_bytes);
        if (uncompress(out.data(), &got, cur->data(), static_cast<uLong>(n)) != Z_OK) bad();
        cur = &out;
        n = got;
        break;
      }
      default: {  // shuffle
        std::vector<unsigned char>& out = other();
        out.resize(n);
        unshuffle(cur->data(), out.data(), n, d.shuffle_size[i]);
        cur = &out;
        break;
      }
    }
  }
  if (n != chunk_bytes) bad();
  std::swap(*cur, d.chunk);
  d.cached = k;
}

void StreamReader::Impl::read_column(int c, std::uint64_t first, std::uint64_t count, void* buf) const {
  if (count == 0) return;
  const ColumnSpec& spec = kColumns[c];
  if (direct[c].on) {
    const Direct& d = direct[c];
    const std::uint64_t cr = info.chunk_rows;
    const std::size_t file_row = d.elem * d.width;
    const bool widen = spec.type == Type::kReal && d.elem == 4;  // float32 stored, double wanted
    const std::size_t mem_row = widen ? 8 * d.width : file_row;
    auto* out = static_cast<unsigned char*>(buf);
    for (std::uint64_t k = first / cr; k * cr < first + count; ++k) {
      decode_chunk(c, k);
      const std::uint64_t a = std::max(first, k * cr), b = std::min(first + count, (k + 1) * cr);
      const unsigned char* src = d.chunk.data() + (a - k * cr) * file_row;
      unsigned char* dst = out + (a - first) * mem_row;
      if (widen) {
        const std::size_t m = (b - a) * d.width;
        for (std::size_t q = 0; q < m; ++q) {
          float f;
          std::memcpy(&f, src + 4 * q, 4);
          const double v = f;
          std::memcpy(dst + 8 * q, &v, 8);
        }
      } else {
        std::memcpy(dst, src, (b - a) * file_row);
      }
    }
    return;
  }
  const hsize_t width = spec.comps == 2 ? 2 : 1;
  hsize_t offset[2] = {first, 0}, cnt[2] = {count, width};
  const int rank = spec.comps == 2 ? 2 : 1;
  hid_t mt = H5T_NATIVE_DOUBLE;
  if (spec.type == Type::kU8) mt = H5T_NATIVE_UINT8;
  if (spec.type == Type::kU32) mt = H5T_NATIVE_UINT32;
  auto read = [&](std::uint64_t a, std::uint64_t n, void* out) {
    offset[0] = a;
    cnt[0] = n;
    Hid fs(H5Dget_space(ds[c].get()), H5Sclose);
    Hid ms(H5Screate_simple(rank, cnt, nullptr), H5Sclose);
    return fs.ok() && ms.ok() && H5Sselect_hyperslab(fs.get(), H5S_SELECT_SET, offset, nullptr, cnt, nullptr) >= 0 &&
           H5Dread(ds[c].get(), mt, ms.get(), fs.get(), xfer, out) >= 0;
  };
  if (read(first, count, buf)) return;
  // Name the chunk that fails: read the rows again a chunk at a time.
  const std::uint64_t cr = info.chunk_rows;
  const std::size_t row_bytes = H5Tget_size(mt) * width;
  std::vector<unsigned char> scratch(cr * row_bytes);
  std::uint64_t bad = first, bad_end = first + count;
  for (std::uint64_t a = first; a < first + count;) {
    const std::uint64_t b = std::min(first + count, (a / cr + 1) * cr);
    if (!read(a, b - a, scratch.data())) {
      bad = (a / cr) * cr;
      bad_end = std::min(bad + cr, rows);
      break;
    }
    a = b;
  }
  fail(where(std::string("/events/") + spec.name),
       fmt_rows(bad, bad_end) + ": cannot read (corrupt data: checksum or decompression failed)");
}

void StreamReader::Impl::read_block(std::uint64_t first, std::uint64_t count, const bool need[kNumCols], Block& b) const {
  b.first = first;
  b.count = count;
  b.time.resize(count);
  b.kind.resize(count);
  b.i.resize(count);
  b.j.resize(count);
  b.outcome.resize(count);
  read_column(kTime, first, count, b.time.data());
  read_column(kKind, first, count, b.kind.data());
  read_column(kI, first, count, b.i.data());
  read_column(kJ, first, count, b.j.data());
  read_column(kOutcome, first, count, b.outcome.data());
  if (need[kWall]) {
    b.wall.assign(count, 0);
    if (on[kWall]) read_column(kWall, first, count, b.wall.data());
  }
  for (int c = kR1; c < kNumCols; ++c) {
    if (!need[c]) continue;
    if (kColumns[c].comps == 2) {
      if (on[c]) {
        b.vec[c].resize(count);
        read_column(c, first, count, b.vec[c].data());
      } else {
        b.vec[c].assign(count, Vec2{kNaN, kNaN});
      }
    } else {
      if (on[c]) {
        b.real[c].resize(count);
        read_column(c, first, count, b.real[c].data());
      } else {
        b.real[c].assign(count, kNaN);
      }
    }
  }
}

// The rows of [first, first + count) before the first chunk that cannot be read.
std::uint64_t StreamReader::Impl::valid_prefix(std::uint64_t first, std::uint64_t count, const bool need[kNumCols]) const {
  const std::uint64_t cr = info.chunk_rows;
  std::uint64_t a = first;
  const std::uint64_t end = first + count;
  Block scratch;
  while (a < end) {
    const std::uint64_t b = std::min(end, (a / cr + 1) * cr);
    try {
      read_block(a, b - a, need, scratch);
    } catch (const StreamError&) {
      return a - first;
    }
    a = b;
  }
  return count;
}

double StreamReader::Impl::time_of(std::uint64_t row) const {
  double t = 0;
  read_column(kTime, row, 1, &t);
  return t;
}

// First row with time >= T (strict: time > T).
std::uint64_t StreamReader::Impl::bound_time(double T, bool strict) const {
  auto before = [&](double t) { return strict ? t <= T : t < T; };
  std::uint64_t lo = 0, hi = rows;
  // Index entries narrow the search to one index interval.
  std::size_t k = 0;
  while (k < index_rows.size() && before(index_times[k])) ++k;  // (entries are few: rows / index_every)
  if (k > 0) lo = index_rows[k - 1];
  if (k < index_rows.size()) hi = index_rows[k];
  std::vector<double> t;
  for (std::uint64_t a = lo; a < hi; a += block_rows) {
    const std::uint64_t m = std::min(block_rows, hi - a);
    t.resize(m);
    read_column(kTime, a, m, t.data());
    for (std::uint64_t q = 0; q < m; ++q) {
      if (!before(t[q])) return a + q;
    }
  }
  return hi;
}

std::string StreamReader::Impl::check_row(const Block& b, std::size_t k, double prev_time) const {
  if (row_ok(b, k, prev_time)) return {};
  const double t = b.time[k];
  const std::uint8_t kind = b.kind[k];
  std::ostringstream os;
  const std::uint64_t row = b.first + k;
  if (!std::isfinite(t) || t < prev_time) {
    os << "event " << row << ": time " << fmt_time(t) << " is not finite or earlier than the previous event's "
       << fmt_time(prev_time);
  } else if (t > time_limit()) {
    os << "event " << row << ": time " << fmt_time(t) << " is after the stream's end time " << fmt_time(time_limit());
  } else if (kind > 3) {
    os << "event " << row << ": kind " << static_cast<int>(kind) << " is not 0..3";
  } else if (b.i[k] >= info.grains || kind == 0) {
    os << "event " << row << ": grain ids " << b.i[k] << ", " << b.j[k] << " out of range (grains = " << info.grains << ")";
  } else if (kind == 2) {
    os << "event " << row << ": sieve outcome " << static_cast<int>(b.outcome[k]) << " is not 0 or 1";
  } else {
    os << "event " << row << ": wall " << static_cast<int>(b.wall[k]) << " is not 0..3";
  }
  return os.str();
}

Engine StreamReader::Impl::engine_at(int keyframe) const {
  if (keyframe < 0) {
    const std::string w = where("/initial/engine");
    Hid eg(H5Gopen2(file.get(), "initial/engine", H5P_DEFAULT), H5Gclose);
    if (!eg.ok()) fail(w, "cannot open group");
    return as_stream_error([&] {
      // The checksum is written from format 1.1 on.
      EngineState st = detail::read_engine_group(eg.get(), info.scene, w, info.version_minor >= 1);
      return Engine::restore(info.scene, std::move(st), w);
    });
  }
  const std::string w = where("/keyframes/engine");
  const auto k = static_cast<hsize_t>(keyframe);
  Hid eg(H5Gopen2(file.get(), "keyframes/engine", H5P_DEFAULT), H5Gclose);
  if (!eg.ok()) fail(w, "group missing");
  EngineState st;
  auto read_row = [&](const char* name, hid_t mt, void* buf, hsize_t width) {
    const std::string wd = w + "/" + name;
    if (H5Lexists(eg.get(), name, H5P_DEFAULT) <= 0) fail(wd, "dataset missing");
    Hid d(H5Dopen2(eg.get(), name, H5P_DEFAULT), H5Dclose);
    Hid fs(H5Dget_space(d.get()), H5Sclose);
    const int rank = width == 0 ? 1 : 2;
    hsize_t dims[2] = {0, 0};
    if (!d.ok() || H5Sget_simple_extent_ndims(fs.get()) != rank) fail(wd, "has the wrong shape");
    H5Sget_simple_extent_dims(fs.get(), dims, nullptr);
    if (dims[0] <= k || (rank == 2 && dims[1] != width)) fail(wd, "has the wrong shape for keyframe " + std::to_string(k));
    hsize_t offset[2] = {k, 0}, cnt[2] = {1, width};
    Hid ms(H5Screate_simple(rank, cnt, nullptr), H5Sclose);
    if (H5Sselect_hyperslab(fs.get(), H5S_SELECT_SET, offset, nullptr, cnt, nullptr) < 0 ||
        H5Dread(d.get(), mt, ms.get(), fs.get(), H5P_DEFAULT, buf) < 0) {
      fail(wd, "keyframe " + std::to_string(k) + ": cannot read (corrupt data)");
    }
  };
  visit_scalars(st, [&](const char* name, auto& v) {
    const bool dbl = std::is_same_v<std::decay_t<decltype(v)>, double>;
    if (optional_scalar(name) && H5Lexists(eg.get(), name, H5P_DEFAULT) <= 0) return;
    read_row(name, dbl ? H5T_NATIVE_DOUBLE : H5T_NATIVE_UINT64, &v, 0);
  });
  const StateSizes z = as_stream_error([&] { return state_sizes(info.scene, st.grains); });
  if (st.grains != info.grains) fail(w + "/grains", "keyframe " + std::to_string(k) + " has a different grain count");
  visit_arrays(st, [&](const char* name, auto& v) {
    if (rest_array(name)) return;  // keyframes never hold resting grains
    using T = typename std::decay_t<decltype(v)>::value_type;
    const hid_t mt = std::is_same_v<T, double> ? H5T_NATIVE_DOUBLE
                     : std::is_same_v<T, std::uint64_t> ? H5T_NATIVE_UINT64
                                                        : H5T_NATIVE_UINT32;
    if (optional_array(name) && H5Lexists(eg.get(), name, H5P_DEFAULT) <= 0) {
      // A stream written before cell_slot: its keyframes hold the dense cell lists.
      st.legacy_cell_n.resize(z.cells);
      st.legacy_cell_m.resize(z.cell_slots);
      read_row("cell_n", H5T_NATIVE_UINT32, st.legacy_cell_n.data(), st.legacy_cell_n.size());
      read_row("cell_m", H5T_NATIVE_UINT32, st.legacy_cell_m.data(), st.legacy_cell_m.size());
      return;
    }
    v.resize(z.of(name));
    read_row(name, mt, v.data(), v.size());
  });
  return as_stream_error([&] { return Engine::restore(info.scene, std::move(st), w); });
}

Snapshot StreamReader::Impl::state_at_keyframe(int keyframe) const {
  if (keyframe < 0) return initial;
  return engine_at(keyframe).snapshot();
}

// ---------------------------------------------------------------------------

StreamReader::StreamReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  impl_->path = path;
  impl_->open();
}
StreamReader::~StreamReader() = default;
StreamReader::StreamReader(StreamReader&&) noexcept = default;
StreamReader& StreamReader::operator=(StreamReader&&) noexcept = default;

const StreamInfo& StreamReader::info() const { return impl_->info; }
Snapshot StreamReader::initial_state() const { return impl_->initial; }

EventColumns StreamReader::read(std::uint64_t first, std::uint64_t count) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  Impl& m = *impl_;
  EventColumns out;
  first = std::min(first, m.rows);
  count = std::min(count, m.rows - first);
  out.first = first;
  out.count = count;
  bool need[kNumCols];
  for (int c = 0; c < kNumCols; ++c) need[c] = m.on[c];
  Block b;
  m.read_block(first, count, need, b);
  out.time = std::move(b.time);
  out.kind = std::move(b.kind);
  out.i = std::move(b.i);
  out.j = std::move(b.j);
  out.outcome = std::move(b.outcome);
  if (m.on[kWall]) out.wall = std::move(b.wall);
  out.r1 = std::move(b.vec[kR1]);
  out.r2 = std::move(b.vec[kR2]);
  out.v1_before = std::move(b.vec[kV1b]);
  out.v2_before = std::move(b.vec[kV2b]);
  out.v1_after = std::move(b.vec[kV1a]);
  out.v2_after = std::move(b.vec[kV2a]);
  out.q = std::move(b.vec[kQ]);
  out.distance = std::move(b.real[kDistance]);
  out.restitution = std::move(b.real[kRestitution]);
  out.energy_lost = std::move(b.real[kEnergyLost]);
  return out;
}

StreamCheck StreamReader::verify(const std::function<void(const ReplayProgress&)>& progress) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  Impl& m = *impl_;
  StreamCheck out;
  auto problem = [&](const std::string& what) {
    out.ok = false;
    if (out.problems.size() < 20 && (out.problems.empty() || out.problems.back() != what)) out.problems.push_back(what);
  };
  bool need[kNumCols];
  for (int c = 0; c < kNumCols; ++c) need[c] = m.on[c];
  std::uint64_t counts[4] = {0, 0, 0, 0}, escapes = 0;
  double prev = m.info.time_start;
  std::size_t next_index = 0;
  Block b;
  std::uint64_t last_progress = 0;
  for (std::uint64_t a = 0; a < m.rows;) {
    const std::uint64_t n = std::min(m.block_rows, m.rows - a);
    try {
      m.read_block(a, n, need, b);
    } catch (const StreamError& e) {
      problem(e.what());
      const std::uint64_t ok = m.valid_prefix(a, n, need);  // check what is readable, then skip the bad chunk
      if (ok > 0) m.read_block(a, ok, need, b);
      if (ok == 0) {
        a = (a / m.info.chunk_rows + 1) * m.info.chunk_rows;
        out.rows_checked = std::min(a, m.rows);
        continue;
      }
    }
    for (std::uint64_t k = 0; k < b.count; ++k) {
      if (!m.row_ok(b, k, prev)) problem(m.where("/events") + ": " + m.check_row(b, k, prev));
      const std::uint8_t kind = b.kind[k];
      if (kind <= 3) ++counts[kind];
      if (kind == 2 && b.outcome[k] == 1) ++escapes;
      if (std::isfinite(b.time[k])) prev = std::max(prev, b.time[k]);
      const std::uint64_t row = b.first + k;
      while (next_index < m.index_rows.size() && m.index_rows[next_index] < row) ++next_index;
      if (next_index < m.index_rows.size() && m.index_rows[next_index] == row &&
          m.index_times[next_index] != b.time[k]) {
        problem(m.where("/index/time") + ": entry " + std::to_string(next_index) + " = " +
                fmt_time(m.index_times[next_index]) + " but event " + std::to_string(row) + " has time " +
                fmt_time(b.time[k]));
      }
    }
    a = b.first + b.count;
    out.rows_checked = a;
    if (progress && a - last_progress >= (1u << 20)) {
      last_progress = a;
      progress({a, m.rows, prev});
    }
  }
  for (std::size_t k = 0; k < m.kf_rows.size(); ++k) {
    const double t_row = m.kf_rows[k] > 0 && m.kf_rows[k] <= m.rows ? m.time_of(m.kf_rows[k] - 1) : m.info.time_start;
    if (m.kf_times[k] < t_row) {
      problem(m.where("/keyframes/time") + ": keyframe " + std::to_string(k) + " is earlier than its event");
    }
  }
  const std::uint64_t reflections = counts[2] - escapes;
  if (m.info.counts_known && (m.info.pairs != counts[0] || m.info.walls != counts[1] ||
                              m.info.sieve_reflections != reflections || m.info.sieve_escapes != escapes ||
                              m.info.injections != counts[3])) {
    problem(m.where("/events") + ": the totals recorded at close differ from the rows counted");
  }
  if (escapes != counts[3] && m.info.complete) {
    problem(m.where("/events") + ": " + std::to_string(escapes) + " sieve escapes but " + std::to_string(counts[3]) +
            " injections");
  }
  m.info.pairs = counts[0];
  m.info.walls = counts[1];
  m.info.sieve_reflections = reflections;
  m.info.sieve_escapes = escapes;
  m.info.injections = counts[3];
  m.info.counts_known = true;
  return out;
}

// ---------------------------------------------------------------------------
// Replay

namespace {

// Where a replay starts and stops.
struct Span {
  std::uint64_t r0 = 0, r1 = 0;  // rows [r0, r1)
  double t0 = 0, t_end = 0;      // on_attach time, on_run_end time
  int keyframe = -1;             // the stored state replay starts from (-1: initial)
  std::uint64_t kf_row = 0;
  double kf_time = 0;
};

}  // namespace

ReplayResult StreamReader::replay(const std::vector<Observer*>& observers, const ReplayOptions& opt) {
  const detail::Silence quiet;  // errors are reported by us, in one line
  Impl& m = *impl_;
  const StreamInfo& in = m.info;
  const Lists obs(observers);
  if (!(opt.sample_interval >= 0) || !std::isfinite(opt.sample_interval)) {
    throw std::invalid_argument("StreamReader::replay: sample_interval must be finite and >= 0");
  }
  const double dt = obs.sample.empty() ? 0.0 : opt.sample_interval;
  struct Xfer {  // checksum checking for this replay only
    Impl& m;
    Xfer(Impl& mm, bool check) : m(mm) {
      m.xfer = check ? H5P_DEFAULT : m.xfer_unchecked.get();
      m.verify_edc = check;
    }
    ~Xfer() {
      m.xfer = H5P_DEFAULT;
      m.verify_edc = true;
    }
  } xfer_scope(m, opt.verify_checksums);
  ReplayMode mode = opt.mode;
  if (mode == ReplayMode::kAuto) mode = in.columns_complete ? ReplayMode::kColumns : ReplayMode::kResimulate;
  if (mode == ReplayMode::kColumns) {
    for (int c : {kR1, kR2, kV1a, kV2a, kDistance}) {
      if (!m.on[c]) {
        fail(m.path, std::string("replay from the columns needs column ") + kColumns[c].name + " (profile " + in.profile +
                         "): replay by re-simulation instead");
      }
    }
  }

  // --- the range
  const ReplayRange& rg = opt.range;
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
  // The stored state to start from: the latest at or before the range's start.
  for (std::size_t k = 0; k < m.kf_rows.size(); ++k) {
    if (m.kf_rows[k] <= sp.r0 && m.kf_times[k] <= sp.t0) {
      sp.keyframe = static_cast<int>(k);
      sp.kf_row = m.kf_rows[k];
      sp.kf_time = m.kf_times[k];
    }
  }
  if (sp.keyframe < 0) sp.kf_time = in.time_start;

  ReplayResult res;
  res.mode = mode;
  res.first_event = sp.r0;
  res.end_event = sp.r1;
  res.time_start = sp.t0;
  res.time_end = sp.t_end;
  res.stream_complete = in.complete;

  const bool exact_start = sp.r0 == sp.kf_row && sp.t0 == sp.kf_time;
  std::uint64_t last_progress = sp.r0;
  auto report = [&](std::uint64_t row, double t) {
    if (opt.progress && row - last_progress >= (1u << 20)) {
      last_progress = row;
      opt.progress({row - sp.r0, sp.r1 - sp.r0, t});
    }
  };
  auto stop_early = [&](const StopAt& s) {
    res.stopped_early = true;
    res.end_event = std::max(sp.r0, std::min(s.row, sp.r1));
    res.warning = s.why + ": replayed " + fmt_rows(sp.r0, res.end_event) + " only (up to the last valid event)";
  };

  if (mode == ReplayMode::kColumns) {
    // ---- replay from the columns
    const bool track = dt > 0 || !exact_start;
    Tracker tr;
    bool need[kNumCols] = {};
    need[kR1] = need[kR2] = need[kV1a] = need[kV2a] = need[kDistance] = true;  // the tracker's
    Block b;
    Snapshot attach_state;
    std::uint64_t row = sp.kf_row;
    double prev = sp.kf_time;
    std::uint64_t stop_row = sp.r1;
    auto read = [&](std::uint64_t a, std::uint64_t n) {
      try {
        m.read_block(a, n, need, b);
      } catch (const StreamError& e) {
        if (!opt.up_to_last_valid) throw;
        const std::uint64_t ok = m.valid_prefix(a, n, need);
        if (ok > 0) m.read_block(a, ok, need, b);
        throw StopAt{a + ok, e.what()};
      }
    };
    auto apply = [&](std::size_t k) {
      const std::uint32_t i = b.i[k];
      switch (b.kind[k]) {
        case 0:
          tr.set(i, b.time[k], b.vec[kR1][k], b.vec[kV1a][k]);
          tr.set(b.j[k], b.time[k], b.vec[kR2][k], b.vec[kV2a][k]);
          tr.count_pair();
          break;
        case 1: tr.set(i, b.time[k], b.vec[kR1][k], b.vec[kV1a][k]); break;
        case 2:
          if (b.outcome[k] == 0) tr.set(i, b.time[k], b.vec[kR1][k], b.vec[kV1a][k]);
          break;
        default:
          tr.set(i, b.time[k], b.vec[kR1][k], b.vec[kV1a][k]);
          tr.set_radius(i, b.real[kDistance][k]);
          break;
      }
    };
    try {
      // Bring the tracker from the stored state to the start of the range.
      if (track) {
        tr.init(in.scene, m.state_at_keyframe(sp.keyframe));
        while (row < sp.r0) {
          const std::uint64_t n = std::min(m.block_rows, sp.r0 - row);
          read(row, n);
          for (std::size_t k = 0; k < b.count; ++k) {
            const std::string bad = m.check_row(b, k, prev);
            if (!bad.empty()) fail(m.where("/events"), bad);
            prev = b.time[k];
            apply(k);
          }
          row += n;
        }
      }
      for (int c = 0; c < kNumCols; ++c) need[c] = true;
      const Sample start = exact_start && sp.keyframe < 0 ? m.initial.view() : Sample{};
      if (exact_start && sp.keyframe < 0) {
        for (Observer* o : obs.all) o->on_attach(in.scene, start);
      } else if (exact_start && !track) {
        attach_state = m.state_at_keyframe(sp.keyframe);
        const Sample s = attach_state.view();
        for (Observer* o : obs.all) o->on_attach(in.scene, s);
      } else {
        const Sample s = tr.at(sp.t0);
        for (Observer* o : obs.all) o->on_attach(in.scene, s);
      }
      // Samples at the absolute times k * dt after the start, as
      // Engine::set_sample_interval schedules them.
      double k_sample = dt > 0 ? std::floor(sp.t0 / dt) + 1.0 : 0.0;
      double next_sample = dt > 0 ? k_sample * dt : kInf;
      auto samples_until = [&](double t) {
        while (next_sample <= t && next_sample <= sp.t_end) {
          const Sample s = tr.at(next_sample);
          for (Observer* o : obs.sample) o->on_sample(s);
          ++res.samples;
          k_sample += 1.0;
          next_sample = k_sample * dt;
        }
      };
      PairCollision pc;
      WallCollision wc;
      SieveEvent se;
      Injection ij;
      ij.mass = in.scene.mass;
      row = sp.r0;
      while (row < stop_row) {
        const std::uint64_t n = std::min(m.block_rows, stop_row - row);
        try {
          read(row, n);
        } catch (StopAt& s) {
          stop_row = s.row;  // the valid rows of this block are in b: deliver them, then stop
          if (b.first != row || b.count != stop_row - row) b.count = 0;
          stop_early(s);
        }
        for (std::size_t k = 0; k < b.count; ++k) {
          if (!m.row_ok(b, k, prev)) {
            const std::string bad = m.check_row(b, k, prev);
            if (!opt.up_to_last_valid) fail(m.where("/events"), bad);
            stop_row = b.first + k;
            stop_early({stop_row, m.where("/events") + ": " + bad});
            break;
          }
          const double t = b.time[k];
          prev = t;
          if (dt > 0) samples_until(t);
          switch (b.kind[k]) {
            case 0:
              if (!obs.pair.empty()) {
                pc.time = t;
                pc.i = b.i[k];
                pc.j = b.j[k];
                pc.r1 = b.vec[kR1][k];
                pc.r2 = b.vec[kR2][k];
                pc.v1_before = b.vec[kV1b][k];
                pc.v2_before = b.vec[kV2b][k];
                pc.v1_after = b.vec[kV1a][k];
                pc.v2_after = b.vec[kV2a][k];
                pc.q = b.vec[kQ][k];
                pc.distance = b.real[kDistance][k];
                pc.restitution = b.real[kRestitution][k];
                pc.energy_lost = b.real[kEnergyLost][k];
                for (Observer* o : obs.pair) o->on_pair(pc);
              }
              break;
            case 1:
              if (!obs.wall.empty()) {
                wc.time = t;
                wc.id = b.i[k];
                wc.wall = static_cast<Wall>(b.wall[k]);
                wc.r = b.vec[kR1][k];
                wc.v_before = b.vec[kV1b][k];
                wc.v_after = b.vec[kV1a][k];
                wc.restitution_t = b.real[kRestitution][k];
                for (Observer* o : obs.wall) o->on_wall(wc);
              }
              break;
            case 2:
              if (!obs.sieve.empty()) {
                se.time = t;
                se.id = b.i[k];
                se.outcome = static_cast<SieveOutcome>(b.outcome[k]);
                se.r = b.vec[kR1][k];
                se.v_before = b.vec[kV1b][k];
                se.v_after = b.vec[kV1a][k];
                for (Observer* o : obs.sieve) o->on_sieve(se);
              }
              break;
            default:
              if (!obs.inj.empty()) {
                ij.time = t;
                ij.id = b.i[k];
                ij.r = b.vec[kR1][k];
                ij.v = b.vec[kV1a][k];
                ij.radius = b.real[kDistance][k];
                ij.attempts = b.j[k];
                for (Observer* o : obs.inj) o->on_injection(ij);
              }
              break;
          }
          if (dt > 0) apply(k);  // the samples' trajectory
        }
        row = std::min(row + n, stop_row);
        report(row, prev);
      }
      if (res.stopped_early) res.time_end = sp.t_end = std::max(sp.t0, prev);
      if (dt > 0) samples_until(sp.t_end);
    } catch (StopAt& s) {  // the range's start is not readable
      stop_early(s);
      res.end_event = sp.r0;
      for (Observer* o : obs.all) o->on_attach(in.scene, m.initial.view());
    }
    for (Observer* o : obs.all) o->on_run_end(sp.t_end);
    return res;
  }

  // ---- replay by re-simulation
  Engine engine = m.engine_at(sp.keyframe);

  // The gate is the engine's only observer: it checks every event against the
  // stream and forwards the range's events and samples to the observers.
  class Gate final : public Observer {
   public:
    Gate(Impl& m, const Lists& obs, const Span& sp, const ReplayOptions& opt, double dt, bool track, ReplayResult& res,
         const std::function<void(std::uint64_t, double)>& report)
        : m_(m), obs_(obs), sp_(sp), opt_(opt), dt_(dt), track_(track), res_(res), report_(report), row_(sp.kf_row) {}
    std::uint32_t wants() const override {
      return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents | (dt_ > 0 ? kSampleEvents : 0u);
    }
    void start(const Snapshot& s) {
      if (track_) tr_.init(m_.info.scene, s);
      else attach_ = s;
    }
    void on_pair(const PairCollision& e) override {
      if (!check(e.time, 0, e.i, e.j, 0)) return;
      if (in_range()) {
        last_ = e.time;
        guard([&] { for (Observer* o : obs_.pair) o->on_pair(e); });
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
        guard([&] { for (Observer* o : obs_.wall) o->on_wall(e); });
      } else if (track_) {
        tr_.set(e.id, e.time, e.r, e.v_after);
      }
      next();
    }
    void on_sieve(const SieveEvent& e) override {
      if (!check(e.time, 2, e.id, 0, static_cast<std::uint8_t>(e.outcome))) return;
      if (in_range()) {
        last_ = e.time;
        guard([&] { for (Observer* o : obs_.sieve) o->on_sieve(e); });
      } else if (track_ && e.outcome == SieveOutcome::kReflected) {
        tr_.set(e.id, e.time, e.r, e.v_after);
      }
      next();
    }
    void on_injection(const Injection& e) override {
      if (!check(e.time, 3, e.id, e.attempts, 0)) return;
      if (in_range()) {
        last_ = e.time;
        guard([&] { for (Observer* o : obs_.inj) o->on_injection(e); });
      } else if (track_) {
        tr_.set(e.id, e.time, e.r, e.v);
        tr_.set_radius(e.id, e.radius);
      }
      next();
    }
    void on_sample(const Sample& s) override {
      if (done_ || s.time > sp_.t_end || s.time <= sp_.t0) return;
      open();
      guard([&] { for (Observer* o : obs_.sample) o->on_sample(s); });
      ++res_.samples;
      last_ = std::max(last_, s.time);
    }
    void open() {
      if (opened_) return;
      opened_ = true;
      if (track_) {
        const Sample s = tr_.at(sp_.t0);
        guard([&] { for (Observer* o : obs_.all) o->on_attach(m_.info.scene, s); });
      } else {
        const Sample s = attach_.view();
        guard([&] { for (Observer* o : obs_.all) o->on_attach(m_.info.scene, s); });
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
      report_(row_, t_);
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
          (kind == 2 && b_.outcome[k] != outcome)) {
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

    Impl& m_;
    const Lists& obs_;
    const Span& sp_;
    const ReplayOptions& opt_;
    double dt_;
    bool track_;
    ReplayResult& res_;
    const std::function<void(std::uint64_t, double)>& report_;
    std::uint64_t row_;
    double t_ = 0;
    double last_ = -kInf;
    bool opened_ = false, done_ = false;
    std::exception_ptr observer_error_;
    Block b_;
    Tracker tr_;
    Snapshot attach_;
  };

  const std::function<void(std::uint64_t, double)> report_fn = report;
  Gate gate(m, obs, sp, opt, dt, !exact_start, res, report_fn);
  gate.start(sp.keyframe < 0 && exact_start ? m.initial : engine.snapshot());
  engine.attach(&gate);
  // The engine schedules samples at k * dt after the stored state's time;
  // the gate drops those before the range's start.
  if (dt > 0) engine.set_sample_interval(dt);
  const double margin = 1e-12 * std::max(1.0, std::abs(sp.t_end));
  try {
    if (sp.r1 > sp.kf_row || dt > 0) {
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
          if (gate.row() < sp.r1) fail(m.path, std::string("re-simulation failed at event ") + std::to_string(gate.row()) + ": " + e.what());
        }
      }
    }
    if (gate.row() < sp.r1) {
      fail(m.where("/events"), "re-simulation reached t = " + fmt_time(engine.time()) + " after event " +
                                   std::to_string(gate.row()) + ", before the range's end (event " +
                                   std::to_string(sp.r1) + "): the stream does not follow from its stored state");
    }
  } catch (const StopAt& s) {
    stop_early(s);
    res.time_end = std::max(sp.t0, gate.last_time());
  }
  gate.finish();
  gate.open();
  for (Observer* o : obs.all) o->on_run_end(res.time_end);
  return res;
}

}  // namespace granular
