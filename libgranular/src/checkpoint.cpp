// granular — checkpoint / restart in HDF5.
//
// A checkpoint holds every bit of the engine's state: the scene's values, the
// grains' records, their pending events, the cell lists (order included), the
// clock, the counters and the generator state. The heap is rebuilt from the
// pending events; its order is a strict total order on (time, id), so the
// restored engine pops the same events in the same order: a resumed run is
// bit-identical to an uninterrupted one. Files are written to PATH.tmp and
// renamed, so a crash never leaves a half-written checkpoint under PATH.
#include <hdf5.h>

#include <cstdio>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine_core.hpp"
#include "granular/version.hpp"

namespace granular {
namespace {

constexpr const char* kFormat = "granular-checkpoint";
constexpr int kFormatVersion = 1;

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

struct File {
  hid_t id = -1;
  ~File() {
    if (id >= 0) H5Fclose(id);
  }
};

// --- writing --------------------------------------------------------------

void attr_double(hid_t loc, const char* name, double v) {
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(loc, name, H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, H5T_NATIVE_DOUBLE, &v);
  H5Aclose(a);
  H5Sclose(sp);
}

void attr_u64(hid_t loc, const char* name, std::uint64_t v) {
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(loc, name, H5T_NATIVE_UINT64, sp, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, H5T_NATIVE_UINT64, &v);
  H5Aclose(a);
  H5Sclose(sp);
}

void attr_string(hid_t loc, const char* name, const std::string& v) {
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, v.size() + 1);
  hid_t sp = H5Screate(H5S_SCALAR);
  hid_t a = H5Acreate2(loc, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, t, v.c_str());
  H5Aclose(a);
  H5Sclose(sp);
  H5Tclose(t);
}

template <typename T>
void dataset(hid_t loc, const char* name, hid_t type, const std::vector<T>& v) {
  hsize_t dims[1] = {v.size()};
  hid_t sp = H5Screate_simple(1, dims, nullptr);
  hid_t d = H5Dcreate2(loc, name, type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (!v.empty()) H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Dclose(d);
  H5Sclose(sp);
}

// --- reading --------------------------------------------------------------

struct Reader {
  std::string path;
  hid_t file;

  bool has_attr(hid_t loc, const char* name) const { return H5Aexists(loc, name) > 0; }

  double get_double(hid_t loc, const char* name) const {
    if (!has_attr(loc, name)) fail(path, std::string("missing attribute ") + name);
    double v = 0;
    hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
    H5Aread(a, H5T_NATIVE_DOUBLE, &v);
    H5Aclose(a);
    return v;
  }
  std::uint64_t get_u64(hid_t loc, const char* name) const {
    if (!has_attr(loc, name)) fail(path, std::string("missing attribute ") + name);
    std::uint64_t v = 0;
    hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
    H5Aread(a, H5T_NATIVE_UINT64, &v);
    H5Aclose(a);
    return v;
  }
  std::string get_string(hid_t loc, const char* name) const {
    if (!has_attr(loc, name)) fail(path, std::string("missing attribute ") + name);
    hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
    hid_t t = H5Aget_type(a);
    if (H5Tget_class(t) != H5T_STRING) fail(path, std::string("attribute ") + name + " is not a string");
    const std::size_t n = H5Tget_size(t);
    std::string s(n, '\0');
    hid_t mt = H5Tcopy(H5T_C_S1);
    H5Tset_size(mt, n);
    H5Aread(a, mt, s.data());
    H5Tclose(mt);
    H5Tclose(t);
    H5Aclose(a);
    s.resize(std::strlen(s.c_str()));
    return s;
  }
  template <typename T>
  std::vector<T> get_vector(hid_t loc, const char* name, hid_t type, std::size_t expect) const {
    if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) fail(path, std::string("missing dataset ") + name);
    hid_t d = H5Dopen2(loc, name, H5P_DEFAULT);
    hid_t sp = H5Dget_space(d);
    hsize_t dims[1] = {0};
    const int rank = H5Sget_simple_extent_ndims(sp);
    if (rank != 1) fail(path, std::string("dataset ") + name + " is not one-dimensional");
    H5Sget_simple_extent_dims(sp, dims, nullptr);
    if (dims[0] != expect) {
      std::ostringstream os;
      os << "dataset " << name << " has " << dims[0] << " values, expected " << expect;
      fail(path, os.str());
    }
    std::vector<T> v(expect);
    if (expect && H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
      fail(path, std::string("cannot read dataset ") + name);
    }
    H5Sclose(sp);
    H5Dclose(d);
    return v;
  }
};

// Every Scene field, by name, for both directions.
#define GRANULAR_SCENE_DOUBLES(X)                                                                  \
  X(width) X(height) X(eps_d) X(delta_cut) X(mass) X(mu) X(mu_wall) X(tc) X(v_threshold)          \
  X(collapse_dt) X(p) X(inject_height) X(init_temperature) X(init_spacing) X(init_fill_height)
#define GRANULAR_SCENE_INTS(X) X(grains) X(collapse_count) X(sieve) X(inject_tries) X(seed) X(sync_every)

}  // namespace

void write_checkpoint_file(const EngineCore& c, const std::string& path, const std::string& tmp);

void Engine::write_checkpoint(const std::string& path) const {
  const std::string tmp = path + ".tmp";
  try {
    write_checkpoint_file(*core_, path, tmp);
  } catch (...) {
    std::remove(tmp.c_str());  // never leave a half-written temporary behind
    throw;
  }
}

void write_checkpoint_file(const EngineCore& c, const std::string& path, const std::string& tmp) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us, in one line
  File f;
  f.id = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f.id < 0) fail(tmp, "cannot create checkpoint file");
  const hid_t root = f.id;
  attr_string(root, "format", kFormat);
  attr_u64(root, "format_version", kFormatVersion);
  attr_string(root, "creator", std::string("granular ") + kVersion);

  hid_t sg = H5Gcreate2(root, "scene", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const Scene& s = c.scene;
#define W_D(name) attr_double(sg, #name, static_cast<double>(s.name));
#define W_I(name) attr_u64(sg, #name, static_cast<std::uint64_t>(s.name));
  GRANULAR_SCENE_DOUBLES(W_D)
  GRANULAR_SCENE_INTS(W_I)
#undef W_D
#undef W_I
  attr_u64(sg, "domain", static_cast<std::uint64_t>(s.domain));
  attr_u64(sg, "init", static_cast<std::uint64_t>(s.init));
  attr_u64(sg, "collapse_model", static_cast<std::uint64_t>(s.collapse_model));
  attr_double(sg, "gravity_x", s.gravity.x);
  attr_double(sg, "gravity_y", s.gravity.y);
  attr_double(sg, "inject_velocity_x", s.inject_velocity.x);
  attr_double(sg, "inject_velocity_y", s.inject_velocity.y);
  attr_string(sg, "source", s.source);
  attr_string(sg, "name", s.name);
  attr_string(sg, "text", s.text);
  attr_string(sg, "init_file", s.init_file);
  H5Gclose(sg);

  hid_t eg = H5Gcreate2(root, "engine", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const std::size_t n = c.g.size();
  attr_u64(eg, "grains", n);
  attr_double(eg, "t_now", c.t_now);
  attr_double(eg, "t_offset", c.t_offset);
  attr_u64(eg, "next_sync", c.next_sync);
  attr_double(eg, "sample_interval", c.sample_interval);
  attr_double(eg, "next_sample", c.next_sample);
  std::vector<std::uint64_t> rs(c.rng.state().begin(), c.rng.state().end());
  dataset(eg, "rng_state", H5T_NATIVE_UINT64, rs);
  const Counters& k = c.counters;
  std::vector<std::uint64_t> cnt = {k.events, k.collisions, k.wall_collisions, k.sieve_reflections, k.sieve_escapes,
                                    k.cell_crossings, k.stale_events, k.samples, k.syncs, k.elastic_by_model};
  dataset(eg, "counters", H5T_NATIVE_UINT64, cnt);
  attr_double(eg, "energy_dissipated", k.energy_dissipated);

  std::vector<double> x(n), y(n), vx(n), vy(n), t(n), r(n), tp(n), tb(n);
  std::vector<std::uint32_t> cell(n), ncoll(n), partner(n), pnc(n), bound(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& a = c.g[i];
    x[i] = a.x; y[i] = a.y; vx[i] = a.vx; vy[i] = a.vy; t[i] = a.t; r[i] = a.r;
    cell[i] = a.cell; ncoll[i] = a.ncoll;
    const auto& e = c.ev[i];
    tp[i] = e.t_pair; tb[i] = e.t_bound; partner[i] = e.partner; pnc[i] = e.partner_ncoll; bound[i] = e.bound;
  }
  dataset(eg, "x", H5T_NATIVE_DOUBLE, x);
  dataset(eg, "y", H5T_NATIVE_DOUBLE, y);
  dataset(eg, "vx", H5T_NATIVE_DOUBLE, vx);
  dataset(eg, "vy", H5T_NATIVE_DOUBLE, vy);
  dataset(eg, "t", H5T_NATIVE_DOUBLE, t);
  dataset(eg, "radius", H5T_NATIVE_DOUBLE, r);
  dataset(eg, "cell", H5T_NATIVE_UINT32, cell);
  dataset(eg, "ncoll", H5T_NATIVE_UINT32, ncoll);
  dataset(eg, "t_pair", H5T_NATIVE_DOUBLE, tp);
  dataset(eg, "t_bound", H5T_NATIVE_DOUBLE, tb);
  dataset(eg, "partner", H5T_NATIVE_UINT32, partner);
  dataset(eg, "partner_ncoll", H5T_NATIVE_UINT32, pnc);
  dataset(eg, "bound", H5T_NATIVE_UINT32, bound);
  dataset(eg, "id", H5T_NATIVE_UINT32, c.ext);
  dataset(eg, "t_last", H5T_NATIVE_DOUBLE, c.t_last);
  dataset(eg, "streak_start", H5T_NATIVE_DOUBLE, c.streak_start);
  dataset(eg, "streak", H5T_NATIVE_UINT32, c.streak);
  dataset(eg, "cell_n", H5T_NATIVE_UINT32, c.cell_n);
  dataset(eg, "cell_m", H5T_NATIVE_UINT32, c.cell_m);
  H5Gclose(eg);
  if (H5Fflush(f.id, H5F_SCOPE_GLOBAL) < 0) fail(tmp, "cannot flush checkpoint file");
  H5Fclose(f.id);
  f.id = -1;
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail(path, "cannot rename " + tmp + " to the checkpoint name");
}

Engine Engine::from_checkpoint(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us, in one line
  File f;
  f.id = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f.id < 0) fail(path, "cannot open checkpoint (missing, truncated or not HDF5)");
  Reader rd{path, f.id};
  if (!rd.has_attr(f.id, "format") || rd.get_string(f.id, "format") != kFormat) {
    fail(path, "not a granular checkpoint (attribute format != \"granular-checkpoint\")");
  }
  const auto ver = rd.get_u64(f.id, "format_version");
  if (ver != static_cast<std::uint64_t>(kFormatVersion)) {
    fail(path, "checkpoint format_version " + std::to_string(ver) + " is not supported (this build reads " +
                   std::to_string(kFormatVersion) + ")");
  }
  if (H5Lexists(f.id, "scene", H5P_DEFAULT) <= 0 || H5Lexists(f.id, "engine", H5P_DEFAULT) <= 0) {
    fail(path, "missing group /scene or /engine");
  }
  Scene s;
  hid_t sg = H5Gopen2(f.id, "scene", H5P_DEFAULT);
#define R_D(name) s.name = static_cast<decltype(s.name)>(rd.get_double(sg, #name));
#define R_I(name) s.name = static_cast<decltype(s.name)>(rd.get_u64(sg, #name));
  GRANULAR_SCENE_DOUBLES(R_D)
  GRANULAR_SCENE_INTS(R_I)
#undef R_D
#undef R_I
  s.domain = static_cast<DomainKind>(rd.get_u64(sg, "domain"));
  s.init = static_cast<InitKind>(rd.get_u64(sg, "init"));
  s.collapse_model = static_cast<CollapseModel>(rd.get_u64(sg, "collapse_model"));
  s.gravity = {rd.get_double(sg, "gravity_x"), rd.get_double(sg, "gravity_y")};
  s.inject_velocity = {rd.get_double(sg, "inject_velocity_x"), rd.get_double(sg, "inject_velocity_y")};
  s.source = rd.get_string(sg, "source");
  s.name = rd.get_string(sg, "name");
  s.text = rd.get_string(sg, "text");
  s.init_file = rd.get_string(sg, "init_file");
  H5Gclose(sg);
  try {
    validate(s);
  } catch (const std::exception& e) {
    fail(path, std::string("stored scene is invalid: ") + e.what());
  }

  std::unique_ptr<EngineCore> core = make_core(s);
  EngineCore& c = *core;
  c.scene = s;
  c.init_cells();
  hid_t eg = H5Gopen2(f.id, "engine", H5P_DEFAULT);
  const std::size_t n = rd.get_u64(eg, "grains");
  c.t_now = rd.get_double(eg, "t_now");
  c.t_offset = rd.get_double(eg, "t_offset");
  c.next_sync = rd.get_u64(eg, "next_sync");
  c.sample_interval = rd.get_double(eg, "sample_interval");
  c.next_sample = rd.get_double(eg, "next_sample");
  const auto rs = rd.get_vector<std::uint64_t>(eg, "rng_state", H5T_NATIVE_UINT64, 4);
  c.rng.set_state({rs[0], rs[1], rs[2], rs[3]});
  const auto cnt = rd.get_vector<std::uint64_t>(eg, "counters", H5T_NATIVE_UINT64, 10);
  Counters& k = c.counters;
  k.events = cnt[0]; k.collisions = cnt[1]; k.wall_collisions = cnt[2]; k.sieve_reflections = cnt[3];
  k.sieve_escapes = cnt[4]; k.cell_crossings = cnt[5]; k.stale_events = cnt[6]; k.samples = cnt[7];
  k.syncs = cnt[8]; k.elastic_by_model = cnt[9];
  k.energy_dissipated = rd.get_double(eg, "energy_dissipated");
  auto D = [&](const char* nm) { return rd.get_vector<double>(eg, nm, H5T_NATIVE_DOUBLE, n); };
  auto U = [&](const char* nm) { return rd.get_vector<std::uint32_t>(eg, nm, H5T_NATIVE_UINT32, n); };
  const auto x = D("x"), y = D("y"), vx = D("vx"), vy = D("vy"), t = D("t"), r = D("radius");
  const auto tp = D("t_pair"), tb = D("t_bound");
  const auto cell = U("cell"), ncoll = U("ncoll"), partner = U("partner"), pnc = U("partner_ncoll"), bound = U("bound");
  c.ext = U("id");
  c.t_last = D("t_last");
  c.streak_start = D("streak_start");
  c.streak = U("streak");
  c.cell_n = rd.get_vector<std::uint32_t>(eg, "cell_n", H5T_NATIVE_UINT32, c.cell_n.size());
  c.cell_m = rd.get_vector<std::uint32_t>(eg, "cell_m", H5T_NATIVE_UINT32, c.cell_m.size());
  H5Gclose(eg);
  c.g.resize(n);
  c.ev.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    auto& a = c.g[i];
    a.x = x[i]; a.y = y[i]; a.vx = vx[i]; a.vy = vy[i]; a.t = t[i]; a.r = r[i];
    a.cell = cell[i]; a.ncoll = ncoll[i];
    if (cell[i] >= c.cell_n.size() || partner[i] >= n || bound[i] > detail::kNoBound || c.ext[i] >= n) {
      fail(path, "grain " + std::to_string(i) + " has an out-of-range cell, partner or event kind");
    }
    auto& e = c.ev[i];
    e.t_pair = tp[i]; e.t_bound = tb[i]; e.partner = partner[i]; e.partner_ncoll = pnc[i];
    e.bound = static_cast<std::uint8_t>(bound[i]);
  }
  for (std::size_t cc = 0; cc < c.cell_n.size(); ++cc) {
    if (c.cell_n[cc] > c.cap) fail(path, "cell " + std::to_string(cc) + " lists more grains than a cell can hold");
    for (std::uint32_t m = 0; m < c.cell_n[cc]; ++m) {
      if (c.cell_m[cc * c.cap + m] >= n) fail(path, "cell " + std::to_string(cc) + " lists a grain out of range");
    }
  }
  c.rebuild_heap();
  return Engine(std::move(core));
}

}  // namespace granular
