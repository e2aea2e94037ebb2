// granular::io — the engine's state (granular/engine_state.hpp) in an HDF5
// group (private).
//
// checkpoint.cpp writes a checkpoint file's /engine with these; the event-
// stream recorder embeds the same group as /initial/engine and stores later
// states ("keyframes") row by row, and the stream reader restores an Engine
// from any of them. Scalars are attributes, arrays one-dimensional datasets,
// with the names of visit_scalars / visit_arrays; the attribute `checksum`
// (u64) is state_checksum of everything else. Every reader throws
// std::runtime_error "WHERE: what is wrong".
#pragma once

#include <cstdint>
#include <string>

#include "granular/engine_state.hpp"
#include "h5.hpp"

namespace granular::detail {

// FNV-1a over every scalar and array of the state, in visit order, as the
// bytes of its native little-endian values (docs/format.md, "Checksums").
std::uint64_t state_checksum(const EngineState& state);

void write_engine_group(hid_t group, const EngineState& state, const std::string& where);
// Reads a state whose array lengths the scene fixes (state_sizes); refuses a
// grain count other than the scene's. With `require_checksum` a missing
// `checksum` attribute is refused; a present one is always verified.
EngineState read_engine_group(hid_t group, const Scene& scene, const std::string& where, bool require_checksum);

}  // namespace granular::detail
