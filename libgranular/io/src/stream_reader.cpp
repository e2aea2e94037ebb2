// granular — StreamReader: opens and checks an event stream, decodes its
// chunks, reads rows and verifies it (docs/format.md). Replay is in
// stream_replay.cpp, the verification in stream_verify.cpp. Replay works in two ways:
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
#include "granular/io/file_kind.hpp"
#include "stream_format.hpp"
#include "stream_reader_impl.hpp"

namespace granular {

using namespace detail::stream;  // NOLINT(google-build-using-namespace): the format's names

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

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

}  // namespace

const char* replay_mode_name(ReplayMode mode) {
  switch (mode) {
    case ReplayMode::kAuto:
      return "auto";
    case ReplayMode::kColumns:
      return "columns";
    case ReplayMode::kResimulate:
      return "resimulate";
  }
  return "unknown";
}

hid_t ReaderState::group(const char* name) const {
  if (H5Lexists(file.get(), name, H5P_DEFAULT) <= 0) fail(where(std::string("/") + name), "group missing");
  const hid_t g = H5Gopen2(file.get(), name, H5P_DEFAULT);
  if (g < 0) fail(where(std::string("/") + name), "cannot open group");
  return g;
}

void ReaderState::open() {
  open_file();
  check_kind();
  read_initial();
  std::uint64_t com[3] = {0, 0, 0};  // committed rows, index entries, keyframes
  read_events(com);
  read_index(com);
}

// Opens the file (SWMR-read for a stream still flagged as being written).
void ReaderState::open_file() {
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
}

// Refuses anything but a granular stream of a major version this build reads.
void ReaderState::check_kind() {
  const hid_t f = file.get();
  if (const detail::Kind kind = detail::kind_of(f);
      kind == detail::Kind::kCheckpoint || kind == detail::Kind::kResults) {
    throw StreamError(io::wrong_kind_message(
        path, kind == detail::Kind::kCheckpoint ? io::FileKind::kCheckpoint : io::FileKind::kResults,
        io::FileKind::kStream));
  }
  if (H5Lexists(f, "h5md", H5P_DEFAULT) <= 0)
    fail(path, "not a granular stream (no /h5md group: an HDF5 file of another kind)");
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
      info.author =
          as_stream_error([&] { return detail::read_attr_string(author.get(), "name", where("/h5md/author")); });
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
      fail(w, "format version " + std::to_string(v[0]) + "." + std::to_string(v[1]) +
                  " not supported (this build reads " + std::to_string(kVersionMajor) + ".x)");
    }
  }
}

// The scene and the initial state.
void ReaderState::read_initial() {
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
      if (!d.ok() || H5Sget_simple_extent_npoints(sp.get()) != static_cast<hssize_t>(n) * comps) {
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
    if (H5Lexists(ig.get(), "asleep", H5P_DEFAULT) > 0) {  // scenes with rest (format 1.3)
      std::vector<double> a(n);
      read("asleep", 1, a.data());
      initial.asleep.resize(n);
      for (std::size_t k = 0; k < n; ++k) initial.asleep[k] = a[k] != 0.0 ? 1 : 0;
    }
    if (H5Lexists(ig.get(), "engine", H5P_DEFAULT) <= 0) fail(where("/initial/engine"), "group missing");
  }
}

// /events: its attributes, the committed counts and every column's dataset.
void ReaderState::read_events(std::uint64_t com[3]) {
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
    if (on[c] && !open_column(eg, c, precision)) all_f64 = false;
  }
  info.events = rows;
  info.columns_complete = all_f64 && std::all_of(std::begin(on), std::end(on), [](bool b) { return b; });
  if (info.complete) {
    as_stream_error([&] {
      const std::uint64_t total = detail::read_attr_u64(eg.get(), "rows", we);
      if (total != rows)
        fail(we, "attribute rows = " + std::to_string(total) + " but committed rows = " + std::to_string(rows));
      info.time_end = detail::read_attr_double(eg.get(), "time_end", we);
      info.pairs = detail::read_attr_u64(eg.get(), "pairs", we);
      info.walls = detail::read_attr_u64(eg.get(), "walls", we);
      info.sieve_reflections = detail::read_attr_u64(eg.get(), "sieve_reflections", we);
      info.sieve_escapes = detail::read_attr_u64(eg.get(), "sieve_escapes", we);
      info.injections = detail::read_attr_u64(eg.get(), "injections", we);
      if (detail::has_attr(eg.get(), "rest_changes"))
        info.rest_changes = detail::read_attr_u64(eg.get(), "rest_changes", we);
    });
    info.counts_known = true;
  }
}

// Opens column c and checks its type, shape and length; false when it is
// stored at float32 (replay from the columns is then not exact).
bool ReaderState::open_column(const Hid& eg, int c, const std::string& precision) {
  bool full = true;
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
    case Type::kF64:
      ok = cls == H5T_FLOAT && size == 8;
      type = "float64";
      break;
    case Type::kU8:
      ok = cls == H5T_INTEGER && size == 1;
      type = "uint8";
      break;
    case Type::kU32:
      ok = cls == H5T_INTEGER && size == 4;
      type = "uint32";
      break;
    case Type::kReal:
      ok = cls == H5T_FLOAT && size == (info.precision == StreamPrecision::kFloat32 ? 4u : 8u);
      type = size == 4 ? "float32" : "float64";
      if (size != 8) full = false;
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
  if (detail::has_attr(ds[c].get(), "unit"))
    unit = as_stream_error([&] { return detail::read_attr_string(ds[c].get(), "unit", w); });
  info.columns.push_back({spec.name, type, spec.comps, unit, H5Dget_storage_size(ds[c].get())});
  info.event_bytes += H5Dget_storage_size(ds[c].get());
  return full;
}

// The row index and the keyframes, checked for order.
void ReaderState::read_index(const std::uint64_t com[3]) {
  const hid_t f = file.get();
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

void ReaderState::setup_direct(int c) {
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
    const H5Z_filter_t id =
        H5Pget_filter2(dcpl.get(), static_cast<unsigned>(i), &flags, &ncd, cd, sizeof name, name, &config);
    ok = id == H5Z_FILTER_SHUFFLE || id == H5Z_FILTER_DEFLATE || id == H5Z_FILTER_FLETCHER32;
    d.filters.push_back(id);
    d.shuffle_size.push_back(id == H5Z_FILTER_SHUFFLE && ncd > 0 ? cd[0] : d.elem);
  }
  d.on = ok;  // unfiltered columns (and anything unusual) go through H5Dread
}

void ReaderState::decode_chunk(int c, std::uint64_t k) const {
  Direct& d = direct[c];
  if (d.cached == k) return;
  d.cached = std::numeric_limits<std::uint64_t>::max();
  const std::uint64_t cr = info.chunk_rows;
  const std::size_t chunk_bytes = cr * d.width * d.elem;
  auto bad = [&] {
    fail(where(std::string("/events/") + kColumns[c].name),
         fmt_rows(k * cr, std::min((k + 1) * cr, rows)) +
             ": cannot read (corrupt data: checksum or decompression failed)");
  };
  hsize_t offset[2] = {k * cr, 0};
  hsize_t stored = 0;
  if (H5Dget_chunk_storage_size(ds[c].get(), offset, &stored) < 0 || stored == 0 || stored > 4 * chunk_bytes + 4096)
    bad();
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

void ReaderState::read_column(int c, std::uint64_t first, std::uint64_t count, void* buf) const {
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

void ReaderState::read_block(std::uint64_t first, std::uint64_t count, const bool need[kNumCols], Block& b) const {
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
std::uint64_t ReaderState::valid_prefix(std::uint64_t first, std::uint64_t count, const bool need[kNumCols]) const {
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

double ReaderState::time_of(std::uint64_t row) const {
  double t = 0;
  read_column(kTime, row, 1, &t);
  return t;
}

// First row with time >= T (strict: time > T).
std::uint64_t ReaderState::bound_time(double T, bool strict) const {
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

std::string ReaderState::check_row(const Block& b, std::size_t k, double prev_time) const {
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
  } else if (kind > 4) {
    os << "event " << row << ": kind " << static_cast<int>(kind) << " is not 0..4";
  } else if (b.i[k] >= info.grains || kind == 0) {
    os << "event " << row << ": grain ids " << b.i[k] << ", " << b.j[k] << " out of range (grains = " << info.grains
       << ")";
  } else if (kind == 2 || kind == 4) {
    os << "event " << row << ": " << (kind == 2 ? "sieve" : "rest") << " outcome " << static_cast<int>(b.outcome[k])
       << " is not 0 or 1";
  } else {
    os << "event " << row << ": wall " << static_cast<int>(b.wall[k]) << " is not 0..3";
  }
  return os.str();
}

Engine ReaderState::engine_at(int keyframe) const {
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
    if (dims[0] <= k || (rank == 2 && dims[1] != width))
      fail(wd, "has the wrong shape for keyframe " + std::to_string(k));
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
    // Resting-grain arrays: in the keyframes of scenes with rest (format 1.3)
    if (rest_array(name) && H5Lexists(eg.get(), name, H5P_DEFAULT) <= 0) return;
    using T = typename std::decay_t<decltype(v)>::value_type;
    const hid_t mt = std::is_same_v<T, double>          ? H5T_NATIVE_DOUBLE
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

Snapshot ReaderState::state_at_keyframe(int keyframe) const {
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

}  // namespace granular
