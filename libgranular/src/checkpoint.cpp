// granular — checkpoint / restart in HDF5.
//
// A checkpoint holds every bit of the engine's state: the scene's values, the
// grains' records, their pending events, the cell lists (order included), the
// clock, the counters and the generator state. The heap is rebuilt from the
// pending events; its order is a strict total order on (time, id), so the
// restored engine pops the same events in the same order: a resumed run is
// bit-identical to an uninterrupted one. The file is built in memory and
// written by replace_file (PATH.tmp, every step checked, then renamed), so a
// crash or a full disk never leaves a half-written checkpoint under PATH.
//
// The state is written and read at an HDF5 location (checkpoint_io.hpp), so
// that event streams embed exactly the same groups; this file adds the file
// wrapper (format tag, in-memory image, atomic replacement).
#include <hdf5.h>

#include <cstdio>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "checkpoint_io.hpp"
#include "granular/atomic_file.hpp"
#include "engine_core.hpp"
#include "granular/version.hpp"

namespace granular {
namespace detail {
namespace {

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw std::runtime_error(where + ": " + what);
}

// Closes an HDF5 identifier at scope exit.
struct Handle {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  Handle(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() {
    if (id >= 0 && close != nullptr) close(id);
  }
};

template <typename T>
hid_t native_type();
template <>
hid_t native_type<double>() { return H5T_NATIVE_DOUBLE; }
template <>
hid_t native_type<std::uint64_t>() { return H5T_NATIVE_UINT64; }
template <>
hid_t native_type<std::uint32_t>() { return H5T_NATIVE_UINT32; }

void write_attr(hid_t loc, const char* name, hid_t type, const void* v, const std::string& where) {
  Handle sp(H5Screate(H5S_SCALAR), H5Sclose);
  Handle a(H5Acreate2(loc, name, type, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (sp.id < 0 || a.id < 0 || H5Awrite(a.id, type, v) < 0) fail(where, std::string("cannot write attribute ") + name);
}

template <typename T>
void write_dataset(hid_t loc, const char* name, const std::vector<T>& v, const std::string& where) {
  const hid_t type = native_type<T>();
  hsize_t dims[1] = {v.size()};
  Handle sp(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Handle d(H5Dcreate2(loc, name, type, sp.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (sp.id < 0 || d.id < 0) fail(where, std::string("cannot create dataset ") + name);
  if (!v.empty() && H5Dwrite(d.id, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
    fail(where, std::string("cannot write dataset ") + name);
  }
}

template <typename T>
std::vector<T> read_dataset(hid_t loc, const char* name, std::size_t expect, const std::string& where) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) fail(where, std::string("missing dataset ") + name);
  Handle d(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  if (d.id < 0) fail(where, std::string("cannot open dataset ") + name);
  Handle sp(H5Dget_space(d.id), H5Sclose);
  hsize_t dims[1] = {0};
  const int rank = H5Sget_simple_extent_ndims(sp.id);
  if (rank != 1) fail(where, std::string("dataset ") + name + " is not one-dimensional");
  H5Sget_simple_extent_dims(sp.id, dims, nullptr);
  if (dims[0] != expect) {
    std::ostringstream os;
    os << "dataset " << name << " has " << dims[0] << " values, expected " << expect;
    fail(where, os.str());
  }
  std::vector<T> v(expect);
  if (expect && H5Dread(d.id, native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
    fail(where, std::string("cannot read dataset ") + name);
  }
  return v;
}

// Every Scene field, by name, for both directions.
#define GRANULAR_SCENE_DOUBLES(X)                                                                  \
  X(width) X(height) X(eps_d) X(delta_cut) X(mass) X(mu) X(mu_wall) X(tc) X(v_threshold)          \
  X(collapse_dt) X(p) X(inject_height) X(init_temperature) X(init_spacing) X(init_fill_height)
#define GRANULAR_SCENE_INTS(X) X(grains) X(collapse_count) X(sieve) X(inject_tries) X(seed) X(sync_every)

constexpr std::size_t kCounters = 10;

}  // namespace

// --- attributes ---------------------------------------------------------------

void write_attr_double(hid_t loc, const char* name, double v, const std::string& where) {
  write_attr(loc, name, H5T_NATIVE_DOUBLE, &v, where);
}

void write_attr_u64(hid_t loc, const char* name, std::uint64_t v, const std::string& where) {
  write_attr(loc, name, H5T_NATIVE_UINT64, &v, where);
}

void write_attr_string(hid_t loc, const char* name, const std::string& v, const std::string& where) {
  Handle t(H5Tcopy(H5T_C_S1), H5Tclose);
  if (t.id < 0 || H5Tset_size(t.id, v.size() + 1) < 0) fail(where, std::string("cannot write attribute ") + name);
  write_attr(loc, name, t.id, v.c_str(), where);
}

bool has_attr(hid_t loc, const char* name) { return H5Aexists(loc, name) > 0; }

double read_attr_double(hid_t loc, const char* name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  double v = 0;
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (a.id < 0 || H5Aread(a.id, H5T_NATIVE_DOUBLE, &v) < 0) fail(where, std::string("cannot read attribute ") + name);
  return v;
}

std::uint64_t read_attr_u64(hid_t loc, const char* name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  std::uint64_t v = 0;
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (a.id < 0 || H5Aread(a.id, H5T_NATIVE_UINT64, &v) < 0) fail(where, std::string("cannot read attribute ") + name);
  return v;
}

std::string read_attr_string(hid_t loc, const char* name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  Handle t(H5Aget_type(a.id), H5Tclose);
  if (a.id < 0 || t.id < 0) fail(where, std::string("cannot read attribute ") + name);
  if (H5Tget_class(t.id) != H5T_STRING) fail(where, std::string("attribute ") + name + " is not a string");
  std::string s;
  if (H5Tis_variable_str(t.id) > 0) {
    Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mt.id, H5T_VARIABLE);
    char* p = nullptr;
    if (H5Aread(a.id, mt.id, &p) < 0) fail(where, std::string("cannot read attribute ") + name);
    if (p != nullptr) s = p;
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(t.id);
  s.assign(n, '\0');
  Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mt.id, n);
  if (H5Aread(a.id, mt.id, s.data()) < 0) fail(where, std::string("cannot read attribute ") + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

// --- the scene ------------------------------------------------------------------

void write_scene_attrs(hid_t sg, const Scene& s, const std::string& where) {
#define W_D(name) write_attr_double(sg, #name, static_cast<double>(s.name), where);
#define W_I(name) write_attr_u64(sg, #name, static_cast<std::uint64_t>(s.name), where);
  GRANULAR_SCENE_DOUBLES(W_D)
  GRANULAR_SCENE_INTS(W_I)
#undef W_D
#undef W_I
  write_attr_u64(sg, "domain", static_cast<std::uint64_t>(s.domain), where);
  write_attr_u64(sg, "init", static_cast<std::uint64_t>(s.init), where);
  write_attr_u64(sg, "collapse_model", static_cast<std::uint64_t>(s.collapse_model), where);
  write_attr_double(sg, "gravity_x", s.gravity.x, where);
  write_attr_double(sg, "gravity_y", s.gravity.y, where);
  write_attr_double(sg, "inject_velocity_x", s.inject_velocity.x, where);
  write_attr_double(sg, "inject_velocity_y", s.inject_velocity.y, where);
  write_attr_string(sg, "source", s.source, where);
  write_attr_string(sg, "name", s.name, where);
  write_attr_string(sg, "text", s.text, where);
  write_attr_string(sg, "init_file", s.init_file, where);
  write_attr_double(sg, "init_packing_fraction", s.init_packing_fraction, where);
  write_attr_double(sg, "init_growth_rate", s.init_growth_rate, where);
  write_attr_u64(sg, "init_max_events", s.init_max_events, where);
  write_attr_u64(sg, "init_start", static_cast<std::uint64_t>(s.init_start), where);
}

Scene read_scene_attrs(hid_t sg, const std::string& where) {
  Scene s;
#define R_D(name) s.name = static_cast<decltype(s.name)>(read_attr_double(sg, #name, where));
#define R_I(name) s.name = static_cast<decltype(s.name)>(read_attr_u64(sg, #name, where));
  GRANULAR_SCENE_DOUBLES(R_D)
  GRANULAR_SCENE_INTS(R_I)
#undef R_D
#undef R_I
  s.domain = static_cast<DomainKind>(read_attr_u64(sg, "domain", where));
  s.init = static_cast<InitKind>(read_attr_u64(sg, "init", where));
  s.collapse_model = static_cast<CollapseModel>(read_attr_u64(sg, "collapse_model", where));
  s.gravity = {read_attr_double(sg, "gravity_x", where), read_attr_double(sg, "gravity_y", where)};
  s.inject_velocity = {read_attr_double(sg, "inject_velocity_x", where), read_attr_double(sg, "inject_velocity_y", where)};
  s.source = read_attr_string(sg, "source", where);
  s.name = read_attr_string(sg, "name", where);
  s.text = read_attr_string(sg, "text", where);
  s.init_file = read_attr_string(sg, "init_file", where);
  // init.kind = "compress" keys: absent from files written before that kind existed.
  if (has_attr(sg, "init_packing_fraction")) s.init_packing_fraction = read_attr_double(sg, "init_packing_fraction", where);
  if (has_attr(sg, "init_growth_rate")) s.init_growth_rate = read_attr_double(sg, "init_growth_rate", where);
  if (has_attr(sg, "init_max_events")) s.init_max_events = read_attr_u64(sg, "init_max_events", where);
  if (has_attr(sg, "init_start")) s.init_start = static_cast<InitStart>(read_attr_u64(sg, "init_start", where));
  try {
    validate(s);
  } catch (const std::exception& e) {
    fail(where, std::string("stored scene is invalid: ") + e.what());
  }
  return s;
}

// --- the engine's state -----------------------------------------------------------

StateSizes state_sizes(const Scene& scene, std::size_t grains) {
  std::unique_ptr<EngineCore> core = make_core(scene);
  core->scene = scene;
  core->init_cells();
  StateSizes z;
  z.grains = grains;
  z.cells = core->cell_n.size();
  z.cell_slots = core->cell_m.size();
  return z;
}

std::size_t StateSizes::of(const char* name) const {
  if (std::strcmp(name, "rng_state") == 0) return 4;
  if (std::strcmp(name, "counters") == 0) return kCounters;
  if (std::strcmp(name, "cell_n") == 0) return cells;
  if (std::strcmp(name, "cell_m") == 0) return cell_slots;
  return grains;
}

EngineState capture_state(const EngineCore& c) {
  EngineState s;
  const std::size_t n = c.g.size();
  s.grains = n;
  s.t_now = c.t_now;
  s.t_offset = c.t_offset;
  s.next_sync = c.next_sync;
  s.sample_interval = c.sample_interval;
  s.next_sample = c.next_sample;
  s.rng_state.assign(c.rng.state().begin(), c.rng.state().end());
  const Counters& k = c.counters;
  s.counters = {k.events, k.collisions, k.wall_collisions, k.sieve_reflections, k.sieve_escapes,
                k.cell_crossings, k.stale_events, k.samples, k.syncs, k.elastic_by_model};
  s.energy_dissipated = k.energy_dissipated;
  s.energy_kept_by_model = k.energy_kept_by_model;
  s.dissipated_comp = c.dissipated_comp;
  s.kept_comp = c.kept_comp;
  s.injection_waits = k.injection_waits;
  s.stall_c0 = c.stall_c0;
  s.stall_t0 = c.stall_t0;
  s.stall_ref = c.stall_ref;
  s.times_shifted = 1;
  for (auto* v : {&s.x, &s.y, &s.vx, &s.vy, &s.t, &s.radius, &s.t_pair, &s.t_bound}) v->resize(n);
  for (auto* v : {&s.cell, &s.ncoll, &s.partner, &s.partner_ncoll, &s.bound}) v->resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& a = c.g[i];
    s.x[i] = a.x; s.y[i] = a.y; s.vx[i] = a.vx; s.vy[i] = a.vy; s.t[i] = a.t; s.radius[i] = a.r;
    s.cell[i] = a.cell; s.ncoll[i] = a.ncoll;
    const auto& e = c.ev[i];
    s.t_pair[i] = e.t_pair; s.t_bound[i] = e.t_bound; s.partner[i] = e.partner; s.partner_ncoll[i] = e.partner_ncoll;
    s.bound[i] = e.bound;
  }
  s.id = c.ext;
  s.t_last = c.t_last;
  s.streak_start = c.streak_start;
  s.streak = c.streak;
  s.cell_n = c.cell_n;
  s.cell_m = c.cell_m;
  return s;
}

Engine restore_engine(const Scene& s, EngineState st, const std::string& where) {
  std::unique_ptr<EngineCore> core = make_core(s);
  EngineCore& c = *core;
  c.scene = s;
  c.init_cells();
  const std::size_t n = st.grains;
  const StateSizes z{n, c.cell_n.size(), c.cell_m.size()};
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (v.size() != z.of(name)) {
      std::ostringstream os;
      os << "dataset " << name << " has " << v.size() << " values, expected " << z.of(name);
      fail(where, os.str());
    }
  });
  c.t_now = st.t_now;
  c.t_offset = st.t_offset;
  c.next_sync = st.next_sync;
  c.sample_interval = st.sample_interval;
  c.next_sample = st.next_sample;
  c.rng.set_state({st.rng_state[0], st.rng_state[1], st.rng_state[2], st.rng_state[3]});
  const auto& cnt = st.counters;
  Counters& k = c.counters;
  k.events = cnt[0]; k.collisions = cnt[1]; k.wall_collisions = cnt[2]; k.sieve_reflections = cnt[3];
  k.sieve_escapes = cnt[4]; k.cell_crossings = cnt[5]; k.stale_events = cnt[6]; k.samples = cnt[7];
  k.syncs = cnt[8]; k.elastic_by_model = cnt[9];
  k.energy_dissipated = st.energy_dissipated;
  k.energy_kept_by_model = st.energy_kept_by_model;
  k.injection_waits = st.injection_waits;
  c.dissipated_comp = st.dissipated_comp;
  c.kept_comp = st.kept_comp;
  if (st.times_shifted == 0) {  // written before these times were shifted: absolute times
    for (double& t : st.t_last) t -= st.t_offset;
    for (double& t : st.streak_start) t -= st.t_offset;
  }
  c.ext = std::move(st.id);
  c.t_last = std::move(st.t_last);
  c.streak_start = std::move(st.streak_start);
  c.streak = std::move(st.streak);
  c.cell_n = std::move(st.cell_n);
  c.cell_m = std::move(st.cell_m);
  c.g.resize(n);
  c.ev.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    auto& a = c.g[i];
    a.x = st.x[i]; a.y = st.y[i]; a.vx = st.vx[i]; a.vy = st.vy[i]; a.t = st.t[i]; a.r = st.radius[i];
    a.cell = st.cell[i]; a.ncoll = st.ncoll[i];
    const bool parked = st.cell[i] == kParked && st.bound[i] == kInjectWait && s.has_injection();
    if ((st.cell[i] >= c.cell_n.size() && !parked) || st.partner[i] >= n || st.bound[i] > kInjectWait ||
        (st.bound[i] == kInjectWait && !parked) || c.ext[i] >= n) {
      fail(where, "grain " + std::to_string(i) + " has an out-of-range cell, partner or event kind");
    }
    if (parked) ++c.waiting;
    auto& e = c.ev[i];
    e.t_pair = st.t_pair[i]; e.t_bound = st.t_bound[i]; e.partner = st.partner[i]; e.partner_ncoll = st.partner_ncoll[i];
    e.bound = static_cast<std::uint8_t>(st.bound[i]);
  }
  for (std::size_t cc = 0; cc < c.cell_n.size(); ++cc) {
    if (c.cell_n[cc] > c.cap) fail(where, "cell " + std::to_string(cc) + " lists more grains than a cell can hold");
    for (std::uint32_t m = 0; m < c.cell_n[cc]; ++m) {
      if (c.cell_m[cc * c.cap + m] >= n) fail(where, "cell " + std::to_string(cc) + " lists a grain out of range");
    }
  }
  // Every grain in a cell is listed by that cell exactly once (the event loop
  // removes a grain from the cell its record names; a grain missing there is
  // a corrupt state, not an engine bug).
  std::vector<std::uint8_t> listed(n, 0);
  for (std::size_t cc = 0; cc < c.cell_n.size(); ++cc) {
    for (std::uint32_t m = 0; m < c.cell_n[cc]; ++m) {
      const std::uint32_t i = c.cell_m[cc * c.cap + m];
      if (c.g[i].cell != cc || listed[i] != 0) {
        fail(where, "cell " + std::to_string(cc) + " lists grain " + std::to_string(i) +
                        (listed[i] != 0 ? " twice" : ", whose record names cell " + std::to_string(c.g[i].cell)));
      }
      listed[i] = 1;
    }
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (listed[i] == 0 && c.g[i].cell != kParked) {
      fail(where, "grain " + std::to_string(i) + " is missing from its cell " + std::to_string(c.g[i].cell));
    }
  }
  c.rebuild_heap();
  c.reset_checks();
  if (st.times_shifted != 0) {  // the stall window was stored: continue it
    c.stall_c0 = st.stall_c0;
    c.stall_t0 = st.stall_t0;
    c.stall_ref = st.stall_ref;
  }
  return EngineAccess::make(std::move(core));
}

void write_engine_group(hid_t eg, const EngineState& st, const std::string& where) {
  write_attr_u64(eg, "grains", st.grains, where);
  write_attr_double(eg, "t_now", st.t_now, where);
  write_attr_double(eg, "t_offset", st.t_offset, where);
  write_attr_u64(eg, "next_sync", st.next_sync, where);
  write_attr_double(eg, "sample_interval", st.sample_interval, where);
  write_attr_double(eg, "next_sample", st.next_sample, where);
  write_dataset(eg, "rng_state", st.rng_state, where);
  write_dataset(eg, "counters", st.counters, where);
  write_attr_double(eg, "energy_dissipated", st.energy_dissipated, where);
  write_attr_double(eg, "energy_kept_by_model", st.energy_kept_by_model, where);
  visit_scalars(st, [&](const char* name, const auto& v) {
    if (!optional_scalar(name) || std::strcmp(name, "energy_kept_by_model") == 0) return;
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, double>) {
      write_attr_double(eg, name, v, where);
    } else {
      write_attr_u64(eg, name, v, where);
    }
  });
  bool past_counters = false;
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (past_counters) write_dataset(eg, name, v, where);
    if (std::strcmp(name, "counters") == 0) past_counters = true;
  });
}

EngineState read_engine_group(hid_t eg, const Scene& scene, const std::string& where) {
  EngineState st;
  st.grains = read_attr_u64(eg, "grains", where);
  st.t_now = read_attr_double(eg, "t_now", where);
  st.t_offset = read_attr_double(eg, "t_offset", where);
  st.next_sync = read_attr_u64(eg, "next_sync", where);
  st.sample_interval = read_attr_double(eg, "sample_interval", where);
  st.next_sample = read_attr_double(eg, "next_sample", where);
  const StateSizes z = state_sizes(scene, st.grains);
  st.rng_state = read_dataset<std::uint64_t>(eg, "rng_state", 4, where);
  st.counters = read_dataset<std::uint64_t>(eg, "counters", kCounters, where);
  st.energy_dissipated = read_attr_double(eg, "energy_dissipated", where);
  if (!optional_scalar("energy_kept_by_model") || has_attr(eg, "energy_kept_by_model")) {
    st.energy_kept_by_model = read_attr_double(eg, "energy_kept_by_model", where);
  }
  visit_scalars(st, [&](const char* name, auto& v) {
    if (!optional_scalar(name) || std::strcmp(name, "energy_kept_by_model") == 0 || !has_attr(eg, name)) return;
    if constexpr (std::is_same_v<std::decay_t<decltype(v)>, double>) {
      v = read_attr_double(eg, name, where);
    } else {
      v = read_attr_u64(eg, name, where);
    }
  });
  bool past_counters = false;
  visit_arrays(st, [&](const char* name, auto& v) {
    if (past_counters) v = read_dataset<typename std::decay_t<decltype(v)>::value_type>(eg, name, z.of(name), where);
    if (std::strcmp(name, "counters") == 0) past_counters = true;
  });
  return st;
}

}  // namespace detail

// --- the checkpoint file ------------------------------------------------------------

namespace {

constexpr const char* kFormat = "granular-checkpoint";
constexpr int kFormatVersion = 1;

struct File {
  hid_t id = -1;
  ~File() {
    if (id >= 0) H5Fclose(id);
  }
};

struct Group {
  hid_t id = -1;
  ~Group() {
    if (id >= 0) H5Gclose(id);
  }
};

}  // namespace

void Engine::write_checkpoint(const std::string& path) const {
  // The file is built in memory (HDF5's core driver, no backing store), so
  // HDF5 itself never writes to disk and cannot fail half-way through a flush
  // or close; its bytes are then written by replace_file, which checks every
  // step and replaces PATH only on success (atomic_file.hpp).
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us, in one line
  std::vector<char> image;
  {
    detail::Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    if (fapl.id < 0 || H5Pset_fapl_core(fapl.id, 1 << 20, 0) < 0) detail::fail(path, "cannot set up the checkpoint in memory");
    File f;
    f.id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.id);
    if (f.id < 0) detail::fail(path, "cannot create checkpoint file (in memory)");
    const hid_t root = f.id;
    detail::write_attr_string(root, "format", kFormat, path);
    detail::write_attr_u64(root, "format_version", kFormatVersion, path);
    detail::write_attr_string(root, "creator", std::string("granular ") + kVersion, path);
    {
      Group sg;
      sg.id = H5Gcreate2(root, "scene", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (sg.id < 0) detail::fail(path, "cannot create group /scene");
      detail::write_scene_attrs(sg.id, core_->scene, path);
    }
    {
      Group eg;
      eg.id = H5Gcreate2(root, "engine", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (eg.id < 0) detail::fail(path, "cannot create group /engine");
      detail::write_engine_group(eg.id, detail::capture_state(*core_), path);
    }
    if (H5Fflush(f.id, H5F_SCOPE_GLOBAL) < 0) detail::fail(path, "cannot flush the checkpoint (in memory)");
    const ssize_t size = H5Fget_file_image(f.id, nullptr, 0);
    if (size <= 0) detail::fail(path, "cannot take the checkpoint's file image");
    image.resize(static_cast<std::size_t>(size));
    if (H5Fget_file_image(f.id, image.data(), image.size()) != size) {
      detail::fail(path, "cannot take the checkpoint's file image");
    }
    const hid_t id = f.id;
    f.id = -1;
    if (H5Fclose(id) < 0) detail::fail(path, "cannot close the checkpoint (in memory)");
  }
  replace_file(path, std::string_view(image.data(), image.size()));
}

Engine Engine::from_checkpoint(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us, in one line
  File f;
  f.id = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f.id < 0) detail::fail(path, "cannot open checkpoint (missing, truncated or not HDF5)");
  if (!detail::has_attr(f.id, "format") || detail::read_attr_string(f.id, "format", path) != kFormat) {
    detail::fail(path, "not a granular checkpoint (attribute format != \"granular-checkpoint\")");
  }
  const auto ver = detail::read_attr_u64(f.id, "format_version", path);
  if (ver != static_cast<std::uint64_t>(kFormatVersion)) {
    detail::fail(path, "checkpoint format_version " + std::to_string(ver) + " is not supported (this build reads " +
                           std::to_string(kFormatVersion) + ")");
  }
  if (H5Lexists(f.id, "scene", H5P_DEFAULT) <= 0 || H5Lexists(f.id, "engine", H5P_DEFAULT) <= 0) {
    detail::fail(path, "missing group /scene or /engine");
  }
  Scene s;
  {
    Group sg;
    sg.id = H5Gopen2(f.id, "scene", H5P_DEFAULT);
    s = detail::read_scene_attrs(sg.id, path);
  }
  Group eg;
  eg.id = H5Gopen2(f.id, "engine", H5P_DEFAULT);
  detail::EngineState st = detail::read_engine_group(eg.id, s, path);
  return detail::restore_engine(s, std::move(st), path);
}

}  // namespace granular
