#include "granular/estimators/named_array.hpp"

#include <stdexcept>
#include <utility>

namespace granular::estimators {

std::size_t NamedArray::size() const {
  std::size_t n = 1;
  for (std::size_t s : shape) n *= s;
  return n;
}

namespace {

void set_shape(NamedArray& a, Shape&& shape, const char* builder) {
  a.shape = std::move(shape.sizes);
  a.dims = std::move(shape.dims);
  a.components = std::move(shape.components);
  if (!a.dims.empty() && a.dims.size() != a.shape.size()) {
    throw std::logic_error(std::string(builder) + ": " + a.name + ": dims do not name every axis");
  }
  if (!a.components.empty() && (a.shape.empty() || a.components.size() != a.shape.back())) {
    throw std::logic_error(std::string(builder) + ": " + a.name + ": components do not match the last axis");
  }
}

}  // namespace

NamedArray make_array(std::string name, Shape shape, std::vector<double> data, std::string unit,
                      std::string description, bool statistical) {
  NamedArray a;
  a.name = std::move(name);
  set_shape(a, std::move(shape), "make_array");
  a.f64 = std::move(data);
  a.unit = std::move(unit);
  a.description = std::move(description);
  a.statistical = statistical;
  if (a.f64.size() != a.size()) {
    throw std::logic_error("make_array: " + a.name + ": data size does not match its shape");
  }
  return a;
}

NamedArray make_int_array(std::string name, Shape shape, std::vector<std::int64_t> data, std::string unit,
                          std::string description) {
  NamedArray a;
  a.name = std::move(name);
  set_shape(a, std::move(shape), "make_int_array");
  a.integer = true;
  a.i64 = std::move(data);
  a.unit = std::move(unit);
  a.description = std::move(description);
  if (a.i64.size() != a.size()) {
    throw std::logic_error("make_int_array: " + a.name + ": data size does not match its shape");
  }
  return a;
}

NamedArray make_scalar(std::string name, double value, std::string unit, std::string description, bool statistical) {
  return make_array(std::move(name), {}, {value}, std::move(unit), std::move(description), statistical);
}

const NamedArray* find_array_or_null(const std::vector<NamedArray>& arrays, std::string_view name) {
  for (const NamedArray& a : arrays) {
    if (a.name == name) return &a;
  }
  return nullptr;
}

const NamedArray& find_array(const std::vector<NamedArray>& arrays, std::string_view name) {
  if (const NamedArray* a = find_array_or_null(arrays, name)) return *a;
  std::string names;
  for (const NamedArray& a : arrays) {
    if (!names.empty()) names += ", ";
    names += a.name;
  }
  throw std::out_of_range("no array named " + std::string(name) + " (have: " + names + ")");
}

}  // namespace granular::estimators
