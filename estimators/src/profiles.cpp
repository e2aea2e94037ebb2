// profiles: density, packing fraction, mean velocity, velocity fluctuations and
// granular temperature on the (x, y) grid, time-averaged exactly along the
// grains' trajectories (paper Fig. 1(b-d); definitions in docs/estimators.md).
//
// Why trajectories and not samples: the flight of every grain between two of
// its events is known exactly, so the time integral of N, m v and m v v over
// each cell costs O(1) per event and has no sampling error; scheduled samples
// cost O(N) each and see the state only at the sample times.
#include <cmath>
#include <limits>
#include <numbers>

#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Offsets in the cell record.
enum : int { kN = 0, kArea = 1, kPx = 2, kPy = 3, kPxx = 4, kPxy = 5, kPyy = 6, kRecord = 7 };

Layout profiles_layout() {
  Layout l;
  l.add("n_time", Site::kCell, 1, "time", "integral over time of the number of grains in the cell");
  l.add("area_time", Site::kCell, 1, "length^2 time", "integral over time of the grains' area pi r^2 in the cell");
  l.add("momentum_time", Site::kCell, 2, "mass length", "integral over time of sum m v (x, y)");
  l.add("momentum_flux_time", Site::kCell, 3, "mass length^2/time", "integral over time of sum m v_a v_b (xx, xy, yy)");
  return l;
}

// Derived profile quantities from raw sums over some area and time.
struct Profile {
  double n, rho, phi, ux, uy, dvx, dvy, temp, temp_full;
};

// Every grain has the scene's mass m, so the mass integral is m n_time.
Profile derive(const double* s, double mass, double area, double duration) {
  Profile p{};
  const double at = area * duration;
  p.n = s[kN] / at;
  p.rho = mass * s[kN] / at;
  p.phi = s[kArea] / at;
  if (s[kN] > 0.0) {
    const double m = mass * s[kN];
    p.ux = s[kPx] / m;
    p.uy = s[kPy] / m;
    const double vxx = s[kPxx] / m, vyy = s[kPyy] / m;
    const double varx = std::max(vxx - p.ux * p.ux, 0.0), vary = std::max(vyy - p.uy * p.uy, 0.0);
    p.dvx = std::sqrt(varx);
    p.dvy = std::sqrt(vary);
    p.temp = 0.5 * (vxx + vary);  // paper: T = (<v_x^2> + <(v_y - <v_y>)^2>) / 2
    p.temp_full = 0.5 * (varx + vary);
  } else {
    p.ux = p.uy = p.dvx = p.dvy = p.temp = p.temp_full = kNaN;
  }
  return p;
}

class Profiles final : public Estimator {
 public:
  Profiles(const Scene& scene, const Options& options) : Profiles(scene, keys().parse("profiles", scene, options)) {}
  Profiles(const Scene& scene, const ProfilesConfig& config)
      : Estimator("profiles", scene, settled(keys(), "profiles", scene, config), profiles_layout()) {}

  static const OptionKeys<ProfilesConfig>& keys() {
    static const OptionKeys<ProfilesConfig> k({});  // the common keys only
    return k;
  }

  std::uint32_t needs() const override { return kNeedFlights; }

  void on_flight(const Flight& f, Sums& out) override {
    const double area = std::numbers::pi * f.radius * f.radius;
    const double m = f.mass;
    for (const FlightPiece& p : f.pieces) {
      double* c = out.cell(f.window, p.cell);
      c[kN] += p.dt;
      c[kArea] += area * p.dt;
      c[kPx] += m * p.iv.x;
      c[kPy] += m * p.iv.y;
      c[kPxx] += m * p.ixx;
      c[kPxy] += m * p.ixy;
      c[kPyy] += m * p.iyy;
    }
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const Grid& g = grid();
    const std::size_t nx = std::size_t(g.nx), ny = std::size_t(g.ny), nc = nx * ny;
    const double T = t.duration();
    std::vector<double> n(nc), rho(nc), phi(nc), u(2 * nc), dv(2 * nc), temp(nc), temp_full(nc);
    for (std::size_t c = 0; c < nc; ++c) {
      const Profile p = derive(t.cell(int(c)), scene().mass, g.cell_area(), T);
      n[c] = p.n;
      rho[c] = p.rho;
      phi[c] = p.phi;
      u[2 * c] = p.ux;
      u[2 * c + 1] = p.uy;
      dv[2 * c] = p.dvx;
      dv[2 * c + 1] = p.dvy;
      temp[c] = p.temp;
      temp_full[c] = p.temp_full;
    }
    std::vector<NamedArray> out = grid_arrays();
    const Shape s1({ny, nx}, {"y", "x"}), s2({ny, nx, 2}, {"y", "x", "component"}, {"x", "y"});
    out.push_back(make_array("number_density", s1, n, "1/length^2", "grains per unit area", true));
    out.push_back(make_array("density", s1, rho, "mass/length^2", "mass density rho", true));
    out.push_back(make_array("packing_fraction", s1, phi, "",
                             "area fraction (grain area of centres in the cell / cell area)", true));
    out.push_back(
        make_array("velocity", s2, u, "length/time", "mean velocity <v> (mass-weighted), components x, y", true));
    out.push_back(make_array("velocity_fluctuation", s2, dv, "length/time",
                             "rms velocity fluctuations delta v_x, delta v_y = sqrt(<v^2> - <v>^2)", true));
    out.push_back(make_array("temperature", s1, temp, "length^2/time^2",
                             "granular temperature T = (<v_x^2> + <(v_y - <v_y>)^2>)/2 (the paper's definition)",
                             true));
    out.push_back(make_array("temperature_full", s1, temp_full, "length^2/time^2",
                             "T = (<(v_x - <v_x>)^2> + <(v_y - <v_y>)^2>)/2", true));
    // Slices across x at the configured heights (rows summed before dividing).
    const std::size_t ns = config().slices.size();
    std::vector<double> sn(ns * nx), srho(ns * nx), sphi(ns * nx), su(ns * nx * 2), sdv(ns * nx * 2), stemp(ns * nx);
    for (std::size_t s = 0; s < ns; ++s) {
      const std::vector<int> rows = slice_rows(s);
      for (std::size_t ix = 0; ix < nx; ++ix) {
        double acc[kRecord] = {};
        for (int iy : rows) {
          const double* c = t.cell(g.cell(int(ix), iy));
          for (int q = 0; q < kRecord; ++q) acc[q] += c[q];
        }
        const Profile p = derive(acc, scene().mass, g.cell_area() * double(rows.size()), T);
        const std::size_t i = s * nx + ix;
        sn[i] = p.n;
        srho[i] = p.rho;
        sphi[i] = p.phi;
        su[2 * i] = p.ux;
        su[2 * i + 1] = p.uy;
        sdv[2 * i] = p.dvx;
        sdv[2 * i + 1] = p.dvy;
        stemp[i] = p.temp;
      }
    }
    const Shape q1({ns, nx}, {"slice", "x"}), q2({ns, nx, 2}, {"slice", "x", "component"}, {"x", "y"});
    out.push_back(
        make_array("slice_number_density", q1, sn, "1/length^2", "number density across x at each slice", true));
    out.push_back(
        make_array("slice_density", q1, srho, "mass/length^2", "density across x at each slice (paper Fig. 1d)", true));
    out.push_back(make_array("slice_packing_fraction", q1, sphi, "", "packing fraction across x at each slice", true));
    out.push_back(make_array("slice_velocity", q2, su, "length/time",
                             "<v> across x at each slice (paper Fig. 1b: y component)", true));
    out.push_back(make_array("slice_velocity_fluctuation", q2, sdv, "length/time",
                             "delta v_x, delta v_y across x at each slice (paper Fig. 1c)", true));
    out.push_back(
        make_array("slice_temperature", q1, stemp, "length^2/time^2", "temperature across x at each slice", true));
    // Bulk mean packing fraction of each slice (columns more than kBulkMargin from the edges).
    const std::vector<int> bulk = bulk_columns();
    std::vector<double> bphi(ns, std::numeric_limits<double>::quiet_NaN());
    for (std::size_t k = 0; k < ns && !bulk.empty(); ++k) {
      double a = 0;
      for (int ix : bulk) a += sphi[k * nx + std::size_t(ix)];
      bphi[k] = a / double(bulk.size());
    }
    out.push_back(make_array(
        "slice_bulk_packing_fraction", {ns}, bphi, "",
        "packing fraction averaged over the bulk columns of each slice (paper: ~90% of close packing)", true));
    return out;
  }
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(Profiles, "profiles",
                            "density, packing fraction, <v>, rms fluctuations, temperature on the grid (Fig. 1b-d)")

std::unique_ptr<Estimator> make_profiles(const Scene& scene, const ProfilesConfig& config) {
  return std::make_unique<Profiles>(scene, config);
}

std::string validate(const Scene& scene, const ProfilesConfig& config) {
  return rule_violation(Profiles::keys(), "profiles", scene, config);
}

}  // namespace granular::estimators
