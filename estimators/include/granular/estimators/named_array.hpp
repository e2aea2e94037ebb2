// granular estimators — named arrays: how every estimator exposes its raw
// state and its results.
//
// An estimator never touches a file. It hands out a list of NamedArray (name,
// shape, data as double or int64, unit, one-line description); the io layer
// (granular/io/results.hpp) writes any such list to an HDF5 group and reads it back, and the
// tools print or merge them without knowing which estimator made them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace granular::estimators {

struct NamedArray {
  std::string name;                 // unique within its list; [a-z0-9_]
  std::vector<std::size_t> shape;   // row-major; {} for a scalar
  bool integer = false;             // true: data in i64, else in f64
  std::vector<double> f64;
  std::vector<std::int64_t> i64;
  std::string unit;                 // e.g. "mass/time^2" ("" for pure numbers)
  std::string description;          // one line
  // Results only: true when the framework should attach error bars
  // (<name>_err, <name>_tau, <name>_converged). Not stored in files.
  bool statistical = false;
  // Read from a file only: the stored value width in bits (0: not read from
  // a file). load_state refuses a narrower type than the estimator writes.
  int stored_bits = 0;

  std::size_t size() const;         // product of shape (1 for a scalar)
};

// Builders.
NamedArray make_array(std::string name, std::vector<std::size_t> shape, std::vector<double> data,
                      std::string unit, std::string description, bool statistical = false);
NamedArray make_int_array(std::string name, std::vector<std::size_t> shape, std::vector<std::int64_t> data,
                          std::string unit, std::string description);
NamedArray make_scalar(std::string name, double value, std::string unit, std::string description,
                       bool statistical = false);

// The array called `name`; throws std::out_of_range naming it and the list.
const NamedArray& find_array(const std::vector<NamedArray>& arrays, std::string_view name);
const NamedArray* find_array_or_null(const std::vector<NamedArray>& arrays, std::string_view name);

}  // namespace granular::estimators
