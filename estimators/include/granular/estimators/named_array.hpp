// granular estimators — named arrays: how every estimator exposes its raw
// state and its results.
//
// An estimator never touches a file. It hands out a list of NamedArray (name,
// shape, data as double or int64, unit, one-line description, and the names
// of its axes and of its components where it has them); the io layer
// (granular/io/results.hpp) writes any such list to an HDF5 group and reads it back, and the
// tools print or merge them without knowing which estimator made them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace granular::estimators {

struct NamedArray {
  std::string name;                // unique within its list; [a-z0-9_]
  std::vector<std::size_t> shape;  // row-major; {} for a scalar
  bool integer = false;            // true: data in i64, else in f64
  std::vector<double> f64;
  std::vector<std::int64_t> i64;
  std::string unit;         // e.g. "mass/time^2" ("" for pure numbers)
  std::string description;  // one line
  // The name of each axis (empty, or one per entry of shape), e.g.
  // {"y", "x", "component"}, and of each entry of the last axis (empty, or
  // shape.back() of them), e.g. {"xx", "xy", "yy"}. Stored as the dataset's
  // attributes `dims` and `components`; X_err, X_tau, X_converged inherit X's.
  std::vector<std::string> dims;
  std::vector<std::string> components;
  // Results only: true when the framework should attach error bars
  // (<name>_err, <name>_tau, <name>_converged). Not stored in files.
  bool statistical = false;
  // Read from a file only: the stored value width in bits (0: not read from
  // a file). load_state refuses a narrower type than the estimator writes.
  int stored_bits = 0;

  std::size_t size() const;  // product of shape (1 for a scalar)
};

// A shape with, optionally, the names of its axes and components: what an
// estimator declares once per kind of result, e.g.
//   const Shape s3({ny, nx, 3}, {"y", "x", "component"}, {"xx", "xy", "yy"});
// A plain list of sizes converts to a Shape without names.
struct Shape {
  std::vector<std::size_t> sizes;
  std::vector<std::string> dims;
  std::vector<std::string> components;
  Shape() = default;
  Shape(std::initializer_list<std::size_t> s) : sizes(s) {}
  Shape(std::vector<std::size_t> s) : sizes(std::move(s)) {}  // NOLINT: implicit on purpose
  Shape(std::vector<std::size_t> s, std::vector<std::string> d, std::vector<std::string> c = {})
      : sizes(std::move(s)), dims(std::move(d)), components(std::move(c)) {}
};

// Builders (throw std::logic_error when the data, the dims or the components
// do not match the shape).
NamedArray make_array(std::string name, Shape shape, std::vector<double> data, std::string unit,
                      std::string description, bool statistical = false);
NamedArray make_int_array(std::string name, Shape shape, std::vector<std::int64_t> data, std::string unit,
                          std::string description);
NamedArray make_scalar(std::string name, double value, std::string unit, std::string description,
                       bool statistical = false);

// The array called `name`; throws std::out_of_range naming it and the list.
const NamedArray& find_array(const std::vector<NamedArray>& arrays, std::string_view name);
const NamedArray* find_array_or_null(const std::vector<NamedArray>& arrays, std::string_view name);

}  // namespace granular::estimators
