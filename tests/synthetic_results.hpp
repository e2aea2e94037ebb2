// Synthetic results files with known answers, written with the HDF5 C API in
// the documented layout (docs/format.md "Results files"): a free-times group
// (state/raw_*, results/tau_*, path_*, flights) and an energy group whose
// Q_x = -kappa dT/dx is built in. Shared by tests/fit_cli_test.cpp and
// tests/fit_bench_file.cpp (the 10^7-flight file for timing `granular fit`).
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

// Throws (the tests see it as a failure; the bench tool prints it).
inline void require(bool ok, const std::string& what) {
  if (!ok) throw std::runtime_error("synthetic results file: " + what);
}

inline double uniform(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
inline double normal(std::mt19937_64& rng) {
  const double u1 = 1.0 - uniform(rng), u2 = uniform(rng);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

// A minimal writer of the results layout (docs/format.md).
class Writer {
 public:
  explicit Writer(const std::string& path, bool results_format = true) {
    file_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    require(file_ >= 0, "cannot create " + path);
    if (results_format) {
      attr_string(file_, "format", "granular-results");
      attr_int(file_, "format_version_major", 1);
      attr_int(file_, "format_version_minor", 0);
      attr_string(file_, "creator", "fit_cli_test");
    }
  }
  ~Writer() { H5Fclose(file_); }
  void group(const std::string& path) {
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t g = H5Gcreate2(file_, path.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT);
    require(g >= 0, "cannot create group " + path);
    H5Gclose(g);
    H5Pclose(lcpl);
  }
  void f64(const std::string& path, std::vector<hsize_t> shape, const std::vector<double>& data,
           const std::string& unit = "", const std::string& description = "test") {
    write(path, shape, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, data.data(), data.size(), unit, description);
  }
  void i64(const std::string& path, std::vector<hsize_t> shape, const std::vector<std::int64_t>& data,
           const std::string& unit = "", const std::string& description = "test") {
    write(path, shape, H5T_STD_I64LE, H5T_NATIVE_INT64, data.data(), data.size(), unit, description);
  }
  void f64(const std::string& path, const std::vector<double>& data, const std::string& unit = "") {
    f64(path, {data.size()}, data, unit);
  }
  void i64(const std::string& path, const std::vector<std::int64_t>& data) { i64(path, {data.size()}, data); }
  // A string attribute of an existing group or dataset (e.g. /scene's width).
  void attr(const std::string& object, const char* name, const std::string& value) {
    const hid_t o = H5Oopen(file_, object.c_str(), H5P_DEFAULT);
    require(o >= 0, "cannot open " + object);
    attr_string(o, name, value);
    H5Oclose(o);
  }

 private:
  static void attr_string(hid_t loc, const char* name, const std::string& value) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    H5Tset_cset(t, H5T_CSET_UTF8);  // as granular::estimators writes them
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(loc, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    const char* p = value.c_str();
    require(H5Awrite(a, t, &p) >= 0, "attribute");
    H5Aclose(a), H5Sclose(sp), H5Tclose(t);
  }
  static void attr_int(hid_t loc, const char* name, std::int64_t v) {
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(loc, name, H5T_STD_I64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
    require(H5Awrite(a, H5T_NATIVE_INT64, &v) >= 0, "attribute");
    H5Aclose(a), H5Sclose(sp);
  }
  void write(const std::string& path, const std::vector<hsize_t>& shape, hid_t file_type, hid_t mem_type,
             const void* data, std::size_t n, const std::string& unit, const std::string& description) {
    std::size_t size = 1;
    for (hsize_t d : shape) size *= d;
    require(size == n, "size of " + path);
    const hid_t sp =
        shape.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr);
    const hid_t d = H5Dcreate2(file_, path.c_str(), file_type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    require(d >= 0, "cannot create dataset " + path);
    if (n > 0) {
      require(H5Dwrite(d, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0, "cannot write " + path);
    }
    attr_string(d, "unit", unit);
    attr_string(d, "description", description);
    H5Dclose(d), H5Sclose(sp);
  }
  hid_t file_ = -1;
};

// Free times: 30% uniform in (0, 1), 70% Pareto with density exponent 2.75
// above 1; 2% censored at an independent time uniform in (0, 20); 400 grains.
struct FreeTimes {
  std::vector<double> time, path;
  std::vector<std::int64_t> censored, grain, window;
};

inline FreeTimes make_free_times(std::size_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  FreeTimes f;
  for (std::size_t i = 0; i < n; ++i) {
    double x = uniform(rng) < 0.3 ? 1.0 - uniform(rng) : std::pow(1.0 - uniform(rng), -1.0 / 1.75);
    std::int64_t c = 0;
    if (uniform(rng) < 0.02) {
      const double cut = 20.0 * uniform(rng);
      if (x > cut && cut > 0.0) x = cut, c = 1;
    }
    f.time.push_back(x);
    f.path.push_back(2.0 * x);
    f.censored.push_back(c);
    f.grain.push_back(static_cast<std::int64_t>(i % 400));
    f.window.push_back(static_cast<std::int64_t>(i % 10));
  }
  return f;
}

// Log-binned histogram of the completed flights: edges, density (per flight and
// unit x), survival at the edges.
inline void histogram(const std::vector<double>& x, const std::vector<std::int64_t>& cens, double lo, double hi,
                      std::size_t nb, std::vector<double>& edges, std::vector<double>& density,
                      std::vector<double>& survival, double& flights) {
  edges.assign(nb + 1, 0.0);
  for (std::size_t i = 0; i <= nb; ++i) edges[i] = lo * std::pow(hi / lo, double(i) / double(nb));
  std::vector<double> count(nb, 0.0);
  flights = 0.0;
  for (std::size_t k = 0; k < x.size(); ++k) {
    if (cens[k] != 0) continue;
    flights += 1.0;
    const auto it = std::upper_bound(edges.begin(), edges.end(), x[k]);
    if (it != edges.begin() && it != edges.end()) count[static_cast<std::size_t>(it - edges.begin()) - 1] += 1.0;
  }
  density.assign(nb, 0.0);
  survival.assign(nb + 1, 0.0);
  for (std::size_t i = 0; i < nb; ++i) density[i] = count[i] / ((edges[i + 1] - edges[i]) * flights);
  for (std::size_t i = nb + 1; i-- > 0;) survival[i] = (i < nb ? survival[i + 1] + count[i] : 0.0);
  for (double& s : survival) s /= flights;
}

inline void write_free_times(Writer& w, const FreeTimes& f, bool raw) {
  const std::string s = "/estimators/free-times/state/", r = "/estimators/free-times/results/";
  w.group("/estimators/free-times/state");
  w.group("/estimators/free-times/results");
  const FreeTimes none;
  const FreeTimes& v = raw ? f : none;
  w.f64(s + "raw_time", v.time, "time");
  w.f64(s + "raw_path", v.path, "length");
  w.f64(s + "raw_chord", v.path, "length");
  w.i64(s + "raw_censored", v.censored);
  w.i64(s + "raw_grain", v.grain);
  w.i64(s + "raw_window", v.window);
  w.i64(s + "raw_dropped", {}, std::vector<std::int64_t>{0});
  std::vector<double> e, d, sv;
  double flights = 0;
  histogram(f.time, f.censored, 0.01, 1e6, 80, e, d, sv, flights);
  w.f64(r + "tau_edges", e, "time");
  w.f64(r + "tau_density", d, "1/time");
  w.f64(r + "tau_survival", sv);
  histogram(f.path, f.censored, 0.02, 2e6, 80, e, d, sv, flights);
  w.f64(r + "path_edges", e, "length");
  w.f64(r + "path_density", d, "1/length");
  w.f64(r + "path_survival", sv);
  w.f64(r + "flights", {}, std::vector<double>{flights});
}

// Energy results with Q_x = -c rho_nu dT/dx built in: c = 4 at slice y = 100,
// c = 1 at y = 50. Cell 5 of each slice has no error bar (left out). The
// block-averaging flags of the inputs (slice_*_converged, as the estimator
// writes them) are `converged` (1 or 0) everywhere; converged < 0 leaves them out.
inline void write_energy(Writer& w, std::uint64_t seed, int converged = 1) {
  const std::string r = "/estimators/energy/results/";
  w.group("/estimators/energy/results");
  const std::size_t nx = 40, ns = 2;
  std::vector<double> x(nx), ys{100.0, 50.0};
  for (std::size_t i = 0; i < nx; ++i) x[i] = -19.5 + double(i);
  std::mt19937_64 rng(seed);
  const double c_of[2] = {4.0, 1.0}, rho_nu = 0.75, s_rho = 0.01, s_g = 0.001;
  std::vector<double> q(ns * nx * 2), qe(ns * nx * 2), g(ns * nx), ge(ns * nx), rn(ns * nx), re(ns * nx);
  for (std::size_t k = 0; k < ns; ++k) {
    const double kappa = c_of[k] * rho_nu, s_q = 0.001 * kappa;
    for (std::size_t i = 0; i < nx; ++i) {
      const std::size_t j = k * nx + i;
      const double g_true = 0.01 * x[i];
      q[2 * j] = -kappa * g_true + s_q * normal(rng);
      q[2 * j + 1] = 0.0;
      qe[2 * j] = s_q, qe[2 * j + 1] = s_q;
      g[j] = g_true + s_g * normal(rng);
      ge[j] = s_g;
      rn[j] = rho_nu + s_rho * normal(rng);
      re[j] = s_rho;
    }
    qe[2 * (k * nx + 5)] = std::nan("");
  }
  w.f64(r + "x", x, "length");
  w.f64(r + "slice_y", ys, "length");
  w.f64(r + "slice_heat_flux_collisional", {ns, nx, 2}, q, "mass length/time^3");
  w.f64(r + "slice_heat_flux_collisional_err", {ns, nx, 2}, qe, "mass length/time^3");
  w.f64(r + "slice_temperature_gradient_x", {ns, nx}, g, "length/time^2");
  w.f64(r + "slice_temperature_gradient_x_err", {ns, nx}, ge, "length/time^2");
  w.f64(r + "slice_rho_nu", {ns, nx}, rn, "mass/(length^2 time)");
  w.f64(r + "slice_rho_nu_err", {ns, nx}, re, "mass/(length^2 time)");
  if (converged >= 0) {
    w.i64(r + "slice_heat_flux_collisional_converged", {ns, nx, 2}, std::vector<std::int64_t>(ns * nx * 2, converged));
    w.i64(r + "slice_temperature_gradient_x_converged", {ns, nx}, std::vector<std::int64_t>(ns * nx, converged));
    w.i64(r + "slice_rho_nu_converged", {ns, nx}, std::vector<std::int64_t>(ns * nx, converged));
  }
}

}  // namespace
