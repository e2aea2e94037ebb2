// granular — the one list of a Scene's fields.
//
// One row per field of Scene: where it lives in a scene file (TOML table and
// key), the member, what an integer may hold, how files store it, whether it
// is part of the scene key, and what it is. It drives
//   - parse_scene: the known tables and keys (an unknown one is refused with
//     this list), and reading every key, in this order;
//   - the io layer's Scene <-> HDF5 attributes (one attribute per field,
//     named after the member; a Vec2 as NAME_x and NAME_y; integers, enums
//     and booleans as u64);
//   - estimators::scene_key, the fields two estimators must agree on to merge.
// validate() holds the value constraints (many involve several fields), with
// messages FILE: KEY = VALUE: CONSTRAINT naming the key of this table.
// docs/scenes.md documents every key; docs/format.md the attributes.
#pragma once

#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <variant>

#include "granular/scene.hpp"

namespace granular {

// The names an enum takes in a scene file, in the order messages list them.
template <typename E>
struct EnumNames;
template <>
struct EnumNames<DomainKind> {
  static constexpr std::pair<std::string_view, DomainKind> kNames[] = {
      {"chute", DomainKind::kChute}, {"periodic", DomainKind::kPeriodic}, {"box", DomainKind::kBox}};
};
template <>
struct EnumNames<CollapseModel> {
  static constexpr std::pair<std::string_view, CollapseModel> kNames[] = {
      {"none", CollapseModel::kNone}, {"tc", CollapseModel::kTC}, {"threshold", CollapseModel::kThreshold}};
};
template <>
struct EnumNames<ImpulseRule> {
  static constexpr std::pair<std::string_view, ImpulseRule> kNames[] = {{"unit_normal", ImpulseRule::kUnitNormal},
                                                                        {"unbiased", ImpulseRule::kUnbiased}};
};
template <>
struct EnumNames<InitKind> {
  static constexpr std::pair<std::string_view, InitKind> kNames[] = {{"lattice", InitKind::kLattice},
                                                                     {"random", InitKind::kRandom},
                                                                     {"file", InitKind::kFile},
                                                                     {"compress", InitKind::kCompress}};
};
template <>
struct EnumNames<InitStart> {
  static constexpr std::pair<std::string_view, InitStart> kNames[] = {{"random", InitStart::kRandom},
                                                                      {"lattice", InitStart::kLattice}};
};

struct SceneField {
  using Member = std::variant<double Scene::*, int Scene::*, std::uint64_t Scene::*, bool Scene::*, Vec2 Scene::*,
                              std::string Scene::*, DomainKind Scene::*, CollapseModel Scene::*, ImpulseRule Scene::*,
                              InitKind Scene::*, InitStart Scene::*>;
  std::string_view table;  // TOML table; "" for provenance (not a key of the file)
  std::string_view key;    // TOML key in that table
  std::string_view attr;   // the member's name: its attribute in files
  Member member;
  // Integers: the range parse_scene accepts (validate() may narrow it).
  std::int64_t lo = std::numeric_limits<std::int64_t>::min();
  std::int64_t hi = std::numeric_limits<std::int64_t>::max();
  bool in_key = false;  // part of the scene key (estimators::scene_key)
  bool later = false;   // absent from files written before init.kind = "compress": optional on read
  std::string_view doc;
};

// Every field, in file order: [scene], [domain], [grains], [collisions],
// [sieve], [injection], [init], [engine], then provenance.
std::span<const SceneField> scene_fields();

}  // namespace granular
