// granular::io — the event-stream format's names and column table, shared by the
// writer (stream_writer.cpp) and the reader (stream_reader.cpp). The format
// itself is specified in docs/format.md; change both together.
#pragma once

#include <hdf5.h>

#include "h5.hpp"

#include <cstdint>
#include <string>

namespace granular::detail::stream {

inline constexpr int kVersionMajor = 1;
// 1.1: /initial/engine carries a checksum; 1.2: the engine states (initial
// and keyframes) store each grain's cell_slot instead of the dense cell lists
// cell_n, cell_m (which earlier streams' states are still read from); 1.3:
// rows of kind 4 (a grain falling asleep or waking, RestChange), the
// keyframes' resting-grain arrays and /initial/asleep in scenes with rest.
inline constexpr int kVersionMinor = 3;
inline constexpr const char* kCreatorName = "granular";
inline constexpr const char* kModule = "granular_events";  // /h5md/modules/<kModule>

enum Col : int {
  kTime,
  kKind,
  kI,
  kJ,
  kOutcome,  // the minimal profile (always recorded)
  kWall,
  kR1,
  kR2,
  kV1b,
  kV2b,
  kV1a,
  kV2a,
  kQ,
  kDistance,
  kRestitution,
  kEnergyLost,
  kNumCols,
};
inline constexpr int kNumMinimal = 5;

enum class Type { kF64, kU8, kU32, kReal };  // kReal: float64 or float32 (the stream's precision)

struct ColumnSpec {
  const char* name;
  Type type;
  int comps;          // 1, or 2 for (rows, 2) vectors
  const char* unit;   // "" for integer codes
  const char* kinds;  // the kinds whose rows use the column
  const char* description;
};

inline constexpr ColumnSpec kColumns[kNumCols] = {
    {"time", Type::kF64, 1, "time", "pair,wall,sieve,injection,rest", "absolute simulated time of the event"},
    {"kind", Type::kU8, 1, "", "pair,wall,sieve,injection,rest", "0 pair, 1 wall, 2 sieve, 3 injection, 4 rest"},
    {"i", Type::kU32, 1, "", "pair,wall,sieve,injection,rest", "pair: grain i; other kinds: the grain"},
    {"j", Type::kU32, 1, "", "pair,injection", "pair: grain j; injection: placements tried; else 0"},
    {"outcome", Type::kU8, 1, "", "sieve,rest", "sieve: 0 reflected, 1 escaped; rest: 1 fell asleep, 0 woken; else 0"},
    {"wall", Type::kU8, 1, "", "wall", "wall: 0 left, 1 right, 2 floor, 3 ceiling; else 0"},
    {"r1", Type::kReal, 2, "length", "pair,wall,sieve,injection,rest",
     "pair: centre of i at contact; wall, sieve: centre at contact; injection: new grain's centre; rest: centre"},
    {"r2", Type::kReal, 2, "length", "pair", "pair: centre of j at contact (as stored: wrapped); else NaN"},
    {"v1_before", Type::kReal, 2, "length/time", "pair,wall,sieve,rest",
     "pair: velocity of i before; wall, sieve, rest: velocity before; injection: NaN"},
    {"v2_before", Type::kReal, 2, "length/time", "pair", "pair: velocity of j before; else NaN"},
    {"v1_after", Type::kReal, 2, "length/time", "pair,wall,sieve,injection,rest",
     "pair: velocity of i after; wall, sieve: velocity after (escape: = before); injection: new grain's velocity; "
     "rest: 0"},
    {"v2_after", Type::kReal, 2, "length/time", "pair", "pair: velocity of j after; else NaN"},
    {"q", Type::kReal, 2, "1", "pair", "pair: unit normal from i to j; else NaN"},
    {"distance", Type::kReal, 1, "length", "pair,injection",
     "pair: |r2 - r1| at contact; injection: new grain's radius; else NaN"},
    {"restitution", Type::kReal, 1, "1", "pair,wall",
     "pair: normal restitution used; wall: tangential factor used; else NaN"},
    {"energy_lost", Type::kReal, 1, "mass*length^2/time^2", "pair", "pair: kinetic energy dissipated; else NaN"},
};

inline int column_index(const std::string& name) {
  for (int c = 0; c < kNumCols; ++c) {
    if (name == kColumns[c].name) return c;
  }
  return -1;
}

// The keyframes' engine-state arrays and scalars live under /keyframes/engine
// with the names of a checkpoint's /engine group (engine_group.hpp).
inline constexpr const char* kCommitted = "/events/committed";  // u64[3]: rows, index entries, keyframes

}  // namespace granular::detail::stream

namespace granular::detail::stream {

using Hid = Handle;  // the io layer's one handle type (h5.hpp)

}  // namespace granular::detail::stream
