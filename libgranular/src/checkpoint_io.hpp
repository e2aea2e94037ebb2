// granular — the engine's state in HDF5, at any location (private).
//
// checkpoint.cpp writes a checkpoint file from these pieces (/scene and
// /engine in a file of its own); the event-stream recorder (stream_writer.cpp)
// embeds the same groups in a stream (/scene, /initial/engine) and stores
// later states ("keyframes") row by row, and the stream reader restores an
// Engine from any of them. Every reader here throws std::runtime_error with a
// one-line message "WHERE: what is wrong", WHERE being the caller's prefix (the
// file name for a checkpoint, "run.h5: /initial/engine" for a stream).
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "engine_core.hpp"

namespace granular::detail {

// The one door into Engine's private core (a friend of Engine).
struct EngineAccess {
  static const EngineCore& core(const Engine& e) { return *e.core_; }
  static EngineCore& core(Engine& e) { return *e.core_; }
  static Engine make(std::unique_ptr<EngineCore> core) { return Engine(std::move(core)); }
};

// Every bit of an engine's state as plain arrays: exactly what a checkpoint's
// /engine group holds (scalars as attributes there, arrays as datasets).
struct EngineState {
  std::uint64_t grains = 0;
  double t_now = 0.0;
  double t_offset = 0.0;
  std::uint64_t next_sync = 0;
  double sample_interval = 0.0;
  double next_sample = 0.0;
  double energy_dissipated = 0.0;
  double energy_kept_by_model = 0.0;
  // Added later (optional_scalar): compensation terms of the two energy sums,
  // Counters::injection_waits, the stall window, and times_shifted = 1 when
  // t_last and streak_start are on the shifted clock (earlier states stored
  // absolute times there; 0 also means the stall window was not stored).
  double dissipated_comp = 0.0;
  double kept_comp = 0.0;
  std::uint64_t injection_waits = 0;
  std::uint64_t stall_c0 = 0;
  double stall_t0 = 0.0;
  double stall_ref = 0.0;
  std::uint64_t times_shifted = 0;
  std::vector<std::uint64_t> rng_state;  // 4 words
  std::vector<std::uint64_t> counters;   // 10 Counters fields, in declaration order
  std::vector<double> x, y, vx, vy, t, radius, t_pair, t_bound, t_last, streak_start;
  std::vector<std::uint32_t> cell, ncoll, partner, partner_ncoll, bound, id, streak;
  // Each grain's position in its cell's list (0 for a grain in no cell): with
  // `cell`, it rebuilds the cell lists in their order, in memory ∝ N.
  std::vector<std::uint32_t> cell_slot;
  // States written before cell_slot stored the dense cell lists instead
  // (cell_n: nx * ny counts, cell_m: nx * ny * cap members); read only, when
  // cell_slot is absent, and turned into cell_slot by restore_engine.
  std::vector<std::uint32_t> legacy_cell_n, legacy_cell_m;
};

// Calls f(name, value) for every scalar (value: double& or std::uint64_t&) and
// f(name, vector&) for every array, in the checkpoint's order. The same names
// are the attribute / dataset names of a checkpoint's /engine group.
// Scalars that states written by earlier versions lack; a reader that does
// not find one leaves it at its default (0): the counters are cumulative, so
// a continuation's own share of them is still exact.
inline bool optional_scalar(std::string_view name) {
  return name == "energy_kept_by_model" || name == "dissipated_comp" || name == "kept_comp" ||
         name == "injection_waits" || name == "stall_c0" || name == "stall_t0" || name == "stall_ref" ||
         name == "times_shifted";
}

template <typename S, typename F>
void visit_scalars(S& s, F&& f) {
  f("grains", s.grains);
  f("t_now", s.t_now);
  f("t_offset", s.t_offset);
  f("next_sync", s.next_sync);
  f("sample_interval", s.sample_interval);
  f("next_sample", s.next_sample);
  f("energy_dissipated", s.energy_dissipated);
  f("energy_kept_by_model", s.energy_kept_by_model);
  f("dissipated_comp", s.dissipated_comp);
  f("kept_comp", s.kept_comp);
  f("injection_waits", s.injection_waits);
  f("stall_c0", s.stall_c0);
  f("stall_t0", s.stall_t0);
  f("stall_ref", s.stall_ref);
  f("times_shifted", s.times_shifted);
}
template <typename S, typename F>
void visit_arrays(S& s, F&& f) {
  f("rng_state", s.rng_state);
  f("counters", s.counters);
  f("x", s.x);
  f("y", s.y);
  f("vx", s.vx);
  f("vy", s.vy);
  f("t", s.t);
  f("radius", s.radius);
  f("cell", s.cell);
  f("ncoll", s.ncoll);
  f("t_pair", s.t_pair);
  f("t_bound", s.t_bound);
  f("partner", s.partner);
  f("partner_ncoll", s.partner_ncoll);
  f("bound", s.bound);
  f("id", s.id);
  f("t_last", s.t_last);
  f("streak_start", s.streak_start);
  f("streak", s.streak);
  f("cell_slot", s.cell_slot);
}

// Arrays that states written by earlier versions lack (read_engine_group and
// the stream reader read the legacy cell_n / cell_m instead).
inline bool optional_array(std::string_view name) { return name == "cell_slot"; }

// Array lengths the scene implies: per grain, rng_state, counters, and the
// legacy cell_n (cells) and cell_m (cell_slots).
struct StateSizes {
  std::size_t grains = 0, cells = 0, cell_slots = 0;
  std::size_t of(const char* name) const;  // the expected length of array `name`
};
StateSizes state_sizes(const Scene& scene, std::size_t grains);

EngineState capture_state(const EngineCore& core);
// Builds an engine from a state read from a file: checks every index is in
// range (messages "WHERE: grain 12 has an out-of-range cell, partner or event
// kind") and rebuilds the event heap.
Engine restore_engine(const Scene& scene, EngineState state, const std::string& where);

// --- HDF5 helpers (every failure throws "WHERE: ...") ----------------------
void write_attr_double(hid_t loc, const char* name, double v, const std::string& where);
void write_attr_u64(hid_t loc, const char* name, std::uint64_t v, const std::string& where);
void write_attr_string(hid_t loc, const char* name, const std::string& v, const std::string& where);
bool has_attr(hid_t loc, const char* name);
double read_attr_double(hid_t loc, const char* name, const std::string& where);
std::uint64_t read_attr_u64(hid_t loc, const char* name, const std::string& where);
std::string read_attr_string(hid_t loc, const char* name, const std::string& where);

// /scene: every Scene field as an attribute, plus the TOML text. Reading
// validates the scene ("WHERE: stored scene is invalid: ...").
void write_scene_attrs(hid_t group, const Scene& scene, const std::string& where);
Scene read_scene_attrs(hid_t group, const std::string& where);

// /engine: scalars as attributes, arrays as one-dimensional datasets.
void write_engine_group(hid_t group, const EngineState& state, const std::string& where);
EngineState read_engine_group(hid_t group, const Scene& scene, const std::string& where);

}  // namespace granular::detail
