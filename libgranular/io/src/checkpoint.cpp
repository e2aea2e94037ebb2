// granular::io — checkpoint files, and the engine's state in any HDF5 group.
//
// A checkpoint holds every bit of the engine's state (Engine::capture_state):
// the scene's values, the grains' records, their pending events, each grain's
// slot in its cell's list (which rebuilds the lists in their order, in space
// ∝ N), the clock, the counters and the generator state.
// Engine::restore rebuilds the heap from the pending events; its order is a
// strict total order on (time, id), so the restored engine pops the same
// events in the same order: a resumed run is bit-identical to an
// uninterrupted one. The file is built in memory and written by replace_file
// (PATH.tmp, every step checked, then renamed), so a crash or a full disk
// never leaves a half-written checkpoint under PATH.
#include "granular/checkpoint.hpp"

#include <cstring>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "engine_group.hpp"
#include "granular/atomic_file.hpp"
#include "granular/io/file_kind.hpp"
#include "granular/version.hpp"
#include "h5.hpp"

namespace granular {
namespace detail {

namespace {

template <typename T>
void hash_value(std::uint64_t& h, const T& v) {
  h = fnv1a(&v, sizeof v, h);
}

}  // namespace

std::uint64_t state_checksum(const EngineState& st) {
  std::uint64_t h = kFnvOffset;
  visit_scalars(st, [&](const char* name, const auto& v) {
    // impulse_rule came after the checksum: hashed only when non-zero, so the
    // checksums of states written before it (which lack it: 0) still match.
    if (std::string_view(name) == "impulse_rule" && v == 0) return;
    // stall_v0 too: hashed only when stored (absent from older states).
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, std::uint64_t>) {
      if (std::string_view(name) == "stall_v0" && v == EngineState::kStallV0Absent) return;
    }
    hash_value(h, v);
  });
  const auto hash_array = [&](const auto& v) {
    const std::uint64_t n = v.size();
    hash_value(h, n);
    if (!v.empty()) h = fnv1a(v.data(), v.size() * sizeof v[0], h);
  };
  const bool legacy = legacy_cells(st);
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (rest_array(name) && v.empty()) return;  // no resting grains: not stored
    if (legacy && optional_array(name)) {
      // A state written before cell_slot: its file stored (and hashed) the
      // dense lists in cell_slot's place.
      hash_array(st.legacy_cell_n);
      hash_array(st.legacy_cell_m);
      return;
    }
    hash_array(v);
  });
  return h;
}

void write_engine_group(hid_t eg, const EngineState& st, const std::string& where) {
  visit_scalars(st, [&](const char* name, const auto& v) {
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, double>) {
      write_attr_double(eg, name, v, where);
    } else {
      write_attr_u64(eg, name, v, where);
    }
  });
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (rest_array(name) && v.empty()) return;  // no resting grains: not stored
    write_vector(eg, name, v, where);
  });
  write_attr_u64(eg, "checksum", state_checksum(st), where);
}

EngineState read_engine_group(hid_t eg, const Scene& scene, const std::string& where, bool require_checksum) {
  EngineState st;
  visit_scalars(st, [&](const char* name, auto& v) {
    if (optional_scalar(name) && !has_attr(eg, name)) return;
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, double>) {
      v = read_attr_double(eg, name, where);
    } else {
      v = read_attr_u64(eg, name, where);
    }
  });
  if (st.grains != static_cast<std::uint64_t>(scene.grains)) {
    fail(where, "attribute grains = " + std::to_string(st.grains) + " differs from the scene's " +
                    std::to_string(scene.grains));
  }
  const StateSizes z = state_sizes(scene, st.grains);
  bool legacy = false;
  visit_arrays(st, [&](const char* name, auto& v) {
    if (rest_array(name) && H5Lexists(eg, name, H5P_DEFAULT) <= 0) return;  // no resting grains stored
    if (optional_array(name) && H5Lexists(eg, name, H5P_DEFAULT) <= 0) {
      legacy = true;
      return;
    }
    v = read_vector<typename std::decay_t<decltype(v)>::value_type>(eg, name, z.of(name), where);
  });
  if (legacy) {  // written before cell_slot: the dense cell lists
    st.legacy_cell_n = read_vector<std::uint32_t>(eg, "cell_n", z.cells, where);
    st.legacy_cell_m = read_vector<std::uint32_t>(eg, "cell_m", z.cell_slots, where);
  }
  if (has_attr(eg, "checksum")) {
    const std::uint64_t stored = read_attr_u64(eg, "checksum", where);
    const std::uint64_t actual = state_checksum(st);
    if (stored != actual) {
      std::ostringstream os;
      os << "checksum mismatch: the state's values were changed after writing (stored " << std::hex << stored
         << ", computed " << actual << ")";
      fail(where, os.str());
    }
  } else if (require_checksum) {
    fail(where, "attribute checksum missing");
  }
  return st;
}

}  // namespace detail

// --- the checkpoint file ------------------------------------------------------------

namespace {

constexpr const char* kFormat = "granular-checkpoint";
// 3: /engine stores each grain's cell_slot instead of the dense cell lists
// cell_n, cell_m (2 and 1, still read); 2: /engine carries `checksum`
// (required from 2 on); 1: no checksum.
constexpr std::uint64_t kFormatVersion = 3;

Engine read_open_checkpoint(hid_t f, const std::string& path) {
  using namespace detail;
  if (const Kind kind = kind_of(f); kind == Kind::kStream || kind == Kind::kResults) {
    fail(path, io::wrong_kind_message(path, kind == Kind::kStream ? io::FileKind::kStream : io::FileKind::kResults,
                                      io::FileKind::kCheckpoint)
                   .substr(path.size() + 2));
  }
  if (!has_attr(f, "format") || read_attr_string(f, "format", path) != kFormat) {
    fail(path, "not a granular checkpoint (attribute format != \"granular-checkpoint\")");
  }
  const std::uint64_t ver = read_attr_u64(f, "format_version", path);
  if (ver > kFormatVersion) {
    fail(path, "checkpoint format_version " + std::to_string(ver) + " is newer than this build reads (" +
                   std::to_string(kFormatVersion) + ")");
  }
  if (ver < 1) fail(path, "checkpoint format_version 0 is not a granular checkpoint version");
  const Handle sg = open_group(f, "scene", path);
  const Scene s = read_scene_attrs(sg.get(), path + ": /scene");
  const Handle eg = open_group(f, "engine", path);
  EngineState st = read_engine_group(eg.get(), s, path + ": /engine", ver >= 2);
  return Engine::restore(s, std::move(st), path + ": /engine");
}

}  // namespace

void write_checkpoint(const Engine& engine, const std::string& path) {
  // The file is built in memory (HDF5's core driver, no backing store), so
  // HDF5 itself never writes to disk and cannot fail half-way through a flush
  // or close; its bytes are then written by replace_file, which checks every
  // step and replaces PATH only on success (atomic_file.hpp).
  using namespace detail;
  std::vector<char> image;
  {
    const Silence quiet;
    Handle f = create_memory_file(path);
    write_attr_string(f.get(), "format", kFormat, path);
    write_attr_u64(f.get(), "format_version", kFormatVersion, path);
    write_attr_string(f.get(), "creator", std::string("granular ") + kVersion, path);
    {
      const Handle sg = create_group(f.get(), "scene", path);
      write_scene_attrs(sg.get(), engine.scene(), path);
    }
    {
      const Handle eg = create_group(f.get(), "engine", path);
      write_engine_group(eg.get(), engine.capture_state(), path);
    }
    image = take_image(f, path);
  }
  replace_file(path, std::string_view(image.data(), image.size()));
}

Engine read_checkpoint(const std::string& path) {
  const detail::Silence quiet;
  detail::Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!f.ok()) detail::fail(path, "cannot open checkpoint (missing, truncated or not HDF5)");
  return read_open_checkpoint(f.get(), path);
}

Engine read_checkpoint_image(std::string_view bytes, const std::string& name) {
  const detail::Silence quiet;
  const detail::Handle f = detail::open_image(bytes, name);
  return read_open_checkpoint(f.get(), name);
}

}  // namespace granular
