// stress: the stress tensor on the grid and the momentum balance per cell
// (paper Eqs. 4-6, Fig. 3(a-c); definitions and the sign convention in
// docs/estimators.md).
//
// Sign convention: sigma_ik = -Pi_ik, Pi_ik the flux of i-momentum through a
// line of normal k, so that (paper Eq. 4)
//   d_t(rho v_i) + d_k(rho v_i v_k) = d_k sigma_ik + rho g_i,
// compression is negative, and a column at rest under g = -|g| y has
// sigma_yy(y) = -int_y^top rho |g| dy'.
//   kinetic:      sigma^k_ab = -(1/(A T)) [int sum m v_a v_b dt - P_a P_b / M]
//                 (integrated exactly along the flights; the mean flow is removed)
//   collisional:  sigma^c_ab = -(1/(A T)) sum_collisions w p_c,a r12_b
//                 (p_c the momentum grain 1 gives grain 2, r12 = r2 - r1, w the
//                 fraction of r12 inside the cell: the Irving-Kirkwood line split)
// Momentum balance per cell holds as an identity over any time window: the
// change of the momentum in the cell equals the momentum carried in across its
// faces by grains and by collisions (branch vectors crossing a face carry p_c),
// plus the gravity impulse, the wall and sieve impulses, and the momentum of
// grains injected minus that of grains escaping.
#include <cmath>
#include <limits>

#include "fields.hpp"
#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

enum : int { kMass = 0, kPx, kPy, kPxx, kPxy, kPyy, kCxx, kCxy, kCyy, kMy, kCellRecord };
// Rare-cell record (walls, sieve, injections, escapes).
enum : int { kWallX = 0, kWallY, kSieveX, kSieveY, kInjX, kInjY, kEscX, kEscY, kRareRecord };
enum : int { kFM = 0, kFKx, kFKy, kFCx, kFCy, kFaceRecord };

Layout stress_layout() {
  Layout l;
  l.add("mass_time", Site::kCell, 1, "mass time", "integral over time of the grains' mass in the cell");
  l.add("momentum_time", Site::kCell, 2, "mass length", "integral over time of sum m v");
  l.add("momentum_flux_time", Site::kCell, 3, "mass length^2/time", "integral over time of sum m v_a v_b (xx, xy, yy)");
  l.add("collisional_virial", Site::kCell, 3, "mass length^2/time",
        "sum over collisions of w p_c,a r12_b (xx, xy, yy; symmetrised)");
  l.add("mass_height_time", Site::kCell, 1, "mass length time",
        "integral over time of sum m y (for the hydrostatic weight)");
  l.add("wall_impulse", Site::kRareCell, 2, "mass length/time", "sum of m (v_after - v_before) at walls in the cell");
  l.add("sieve_impulse", Site::kRareCell, 2, "mass length/time", "sum of m (v_after - v_before) at sieve reflections");
  l.add("injected_momentum", Site::kRareCell, 2, "mass length/time", "sum of m v of grains injected in the cell");
  l.add("escaped_momentum", Site::kRareCell, 2, "mass length/time", "sum of m v of grains escaping from the cell");
  for (Site s : {Site::kXFace, Site::kYFace}) {
    const char* axis = s == Site::kXFace ? "x" : "y";
    const std::string pre = std::string(axis) + "face_";
    l.add(pre + "mass", s, 1, "mass",
          std::string("sum of dir m over grains crossing (dir = +1 towards +") + axis + ")");
    l.add(pre + "kinetic", s, 2, "mass length/time", "sum of dir m v over grains crossing");
    l.add(pre + "collisional", s, 2, "mass length/time", "sum of dir p_c over branch vectors crossing (grain 1 -> 2)");
  }
  return l;
}

struct Cell {
  double rho = kNaN, ux = kNaN, uy = kNaN;
  double kxx = kNaN, kxy = kNaN, kyy = kNaN;     // kinetic stress
  double cxx = 0, cxy = 0, cyy = 0;              // collisional stress
  double sxx = kNaN, sxy = kNaN, syy = kNaN;     // total
  double cvxx = kNaN, cvxy = kNaN, cvyy = kNaN;  // rho u_a u_b (convective flux)
};

Cell derive(const double* s, double at) {
  Cell c;
  c.rho = s[kMass] / at;
  c.cxx = -s[kCxx] / at;
  c.cxy = -s[kCxy] / at;
  c.cyy = -s[kCyy] / at;
  if (s[kMass] > 0.0) {
    const double m = s[kMass];
    c.ux = s[kPx] / m;
    c.uy = s[kPy] / m;
    c.kxx = -(s[kPxx] - s[kPx] * s[kPx] / m) / at;
    c.kxy = -(s[kPxy] - s[kPx] * s[kPy] / m) / at;
    c.kyy = -(s[kPyy] - s[kPy] * s[kPy] / m) / at;
    c.cvxx = s[kPx] * s[kPx] / m / at;
    c.cvxy = s[kPx] * s[kPy] / m / at;
    c.cvyy = s[kPy] * s[kPy] / m / at;
  } else {
    c.kxx = c.kxy = c.kyy = 0.0;  // no grain ever: no kinetic stress
    c.cvxx = c.cvxy = c.cvyy = 0.0;
  }
  c.sxx = c.kxx + c.cxx;
  c.sxy = c.kxy + c.cxy;
  c.syy = c.kyy + c.cyy;
  return c;
}

class Stress final : public Estimator {
 public:
  Stress(const Scene& scene, const Options& options) : Stress(scene, keys().parse("stress", scene, options)) {}
  Stress(const Scene& scene, const StressConfig& config)
      : Estimator("stress", scene, settled(keys(), "stress", scene, config), stress_layout()) {}

  static const OptionKeys<StressConfig>& keys() {
    static const OptionKeys<StressConfig> k({});  // the common keys only
    return k;
  }

  std::uint32_t needs() const override { return kNeedFlights | kNeedBranches | kNeedPoints; }

  void on_flight(const Flight& f, Sums& out) override {
    const double m = f.mass;
    for (const FlightPiece& p : f.pieces) {
      double* c = out.cell(f.window, p.cell);
      c[kMass] += m * p.dt;
      c[kPx] += m * p.iv.x;
      c[kPy] += m * p.iv.y;
      c[kPxx] += m * p.ixx;
      c[kPxy] += m * p.ixy;
      c[kPyy] += m * p.iyy;
      c[kMy] += m * p.ir.y;
    }
    for (const FaceCrossing& x : f.crossings) {
      double* r = x.axis == Axis::kX ? out.xface(f.window, x.face) : out.yface(f.window, x.face);
      const double d = x.dir;
      r[kFM] += d * m;
      r[kFKx] += d * m * x.v.x;
      r[kFKy] += d * m * x.v.y;
    }
  }

  void on_branch(const Branch& b, Sums& out) override {
    const PairCollision& e = *b.event;
    const Vec2 pc = b.mass2 * (e.v2_after - e.v2_before);  // momentum from grain 1 to grain 2
    const Vec2 r = b.r12;
    const double txx = pc.x * r.x, txy = 0.5 * (pc.x * r.y + pc.y * r.x), tyy = pc.y * r.y;
    for (const BranchPiece& p : b.pieces) {
      double* c = out.cell(b.window, p.cell);
      c[kCxx] += p.w * txx;
      c[kCxy] += p.w * txy;
      c[kCyy] += p.w * tyy;
    }
    for (const FaceCrossing& x : b.crossings) {
      double* f = x.axis == Axis::kX ? out.xface(b.window, x.face) : out.yface(b.window, x.face);
      f[kFCx] += x.dir * pc.x;
      f[kFCy] += x.dir * pc.y;
    }
  }

  void on_point(const PointEvent& p, Sums& out) override {
    if (p.cell < 0) return;
    double* c = out.rare(p.window, p.cell);
    const Vec2 dp = p.mass * (p.v_after - p.v_before);
    switch (p.kind) {
      case PointKind::kWall:
        c[kWallX] += dp.x;
        c[kWallY] += dp.y;
        break;
      case PointKind::kSieveReflection:
        c[kSieveX] += dp.x;
        c[kSieveY] += dp.y;
        break;
      case PointKind::kInjection:
        c[kInjX] += dp.x;
        c[kInjY] += dp.y;
        break;
      case PointKind::kEscape:
        c[kEscX] -= dp.x;  // dp = -m v_before: store the momentum removed
        c[kEscY] -= dp.y;
        break;
      case PointKind::kSleep:  // the momentum removed by sleeping is not booked (docs/estimators.md)
      case PointKind::kWake:
        break;
    }
  }

 protected:
  // Stress in 2-D is a force per length; its divergence a force per area.
  static constexpr const char* kStressUnit = "mass/time^2";
  static constexpr const char* kForceDensityUnit = "mass/(length time^2)";

  // The per-cell gradients the row and slice arrays reuse.
  struct Gradients {
    std::vector<double> bal, dxsxy, dysyy;  // balance (x, y), d_x sigma_xy, d_y sigma_yy per cell
  };

  std::vector<NamedArray> evaluate(const Totals& t) const override {
    std::vector<NamedArray> out = grid_arrays();
    const Gradients d = add_cell_arrays(t, out);
    add_row_arrays(t, d, out);
    add_slice_arrays(t, d, out);
    return out;
  }

  // Per cell: density, velocity, the stresses, their divergences, the
  // momentum balance and the exact per-cell momentum budget.
  Gradients add_cell_arrays(const Totals& t, std::vector<NamedArray>& out) const {
    const Grid& g = grid();
    const int nx = g.nx, ny = g.ny;
    const std::size_t nc = std::size_t(nx) * ny, sx = std::size_t(nx), sy = std::size_t(ny);
    const double at = g.cell_area() * t.duration();
    const Vec2 grav = scene().gravity;
    const char* su = kStressUnit;
    const char* du = kForceDensityUnit;
    Gradients d;
    std::vector<Cell> cells(nc);
    for (std::size_t c = 0; c < nc; ++c) cells[c] = derive(t.cell(int(c)), at);
    const auto at_cell = [&](int ix, int iy) -> const Cell& { return cells[std::size_t(g.cell(ix, iy))]; };

    std::vector<double> rho(nc), u(2 * nc), sk(3 * nc), sc(3 * nc), s(3 * nc), flux(3 * nc), pressure(nc), divs(2 * nc),
        rhog(2 * nc), divc(2 * nc);
    d.bal.resize(2 * nc);
    d.dxsxy.resize(nc);
    d.dysyy.resize(nc);
    std::vector<double>&bal = d.bal, &dxsxy = d.dxsxy, &dysyy = d.dysyy;
    std::vector<double> in_kin(2 * nc), in_coll(2 * nc), wall(2 * nc), sieve(2 * nc), inj(2 * nc), esc(2 * nc),
        rate(2 * nc), mass_rate(nc);
    for (int iy = 0; iy < ny; ++iy) {
      for (int ix = 0; ix < nx; ++ix) {
        const std::size_t c = std::size_t(g.cell(ix, iy));
        const Cell& k = cells[c];
        rho[c] = k.rho;
        u[2 * c] = k.ux;
        u[2 * c + 1] = k.uy;
        sk[3 * c] = k.kxx, sk[3 * c + 1] = k.kxy, sk[3 * c + 2] = k.kyy;
        sc[3 * c] = k.cxx, sc[3 * c + 1] = k.cxy, sc[3 * c + 2] = k.cyy;
        s[3 * c] = k.sxx, s[3 * c + 1] = k.sxy, s[3 * c + 2] = k.syy;
        flux[3 * c] = k.cvxx - k.sxx, flux[3 * c + 1] = k.cvxy - k.sxy, flux[3 * c + 2] = k.cvyy - k.syy;
        pressure[c] = -0.5 * (k.sxx + k.syy);
        const double dsxx = detail::ddx(g, ix, iy, [&](int a, int b) { return at_cell(a, b).sxx; });
        const double dsxy_x = detail::ddx(g, ix, iy, [&](int a, int b) { return at_cell(a, b).sxy; });
        const double dsxy_y = detail::ddy(g, ix, iy, [&](int a, int b) { return at_cell(a, b).sxy; });
        const double dsyy = detail::ddy(g, ix, iy, [&](int a, int b) { return at_cell(a, b).syy; });
        const double dcxx = detail::ddx(g, ix, iy, [&](int a, int b) { return at_cell(a, b).cvxx; });
        const double dcxy_x = detail::ddx(g, ix, iy, [&](int a, int b) { return at_cell(a, b).cvxy; });
        const double dcxy_y = detail::ddy(g, ix, iy, [&](int a, int b) { return at_cell(a, b).cvxy; });
        const double dcyy = detail::ddy(g, ix, iy, [&](int a, int b) { return at_cell(a, b).cvyy; });
        divs[2 * c] = dsxx + dsxy_y;
        divs[2 * c + 1] = dsxy_x + dsyy;
        rhog[2 * c] = k.rho * grav.x;
        rhog[2 * c + 1] = k.rho * grav.y;
        divc[2 * c] = dcxx + dcxy_y;
        divc[2 * c + 1] = dcxy_x + dcyy;
        // Walls and the sieve act on the grains of the cell like a body force.
        const double* cl0 = t.rare(int(c));
        bal[2 * c] = divs[2 * c] + rhog[2 * c] - divc[2 * c] + (cl0[kWallX] + cl0[kSieveX]) / at;
        bal[2 * c + 1] = divs[2 * c + 1] + rhog[2 * c + 1] - divc[2 * c + 1] + (cl0[kWallY] + cl0[kSieveY]) / at;
        dxsxy[c] = dsxy_x;
        dysyy[c] = dsyy;
        // The exact per-cell balance, per unit area and time.
        const double* cl = t.cell(int(c));
        const double* rc = t.rare(int(c));
        const double* fl = t.xface(detail::left_face(g, ix, iy));
        const double* fr = t.xface(detail::right_face(g, ix, iy));
        const double* fb = t.yface(detail::bottom_face(g, ix, iy));
        const double* ft = t.yface(detail::top_face(g, ix, iy));
        for (int d = 0; d < 2; ++d) {
          in_kin[2 * c + d] = (fl[kFKx + d] - fr[kFKx + d] + fb[kFKx + d] - ft[kFKx + d]) / at;
          in_coll[2 * c + d] = (fl[kFCx + d] - fr[kFCx + d] + fb[kFCx + d] - ft[kFCx + d]) / at;
          wall[2 * c + d] = rc[kWallX + d] / at;
          sieve[2 * c + d] = rc[kSieveX + d] / at;
          inj[2 * c + d] = rc[kInjX + d] / at;
          esc[2 * c + d] = -rc[kEscX + d] / at;
          const double gd = d == 0 ? grav.x : grav.y;
          rate[2 * c + d] = in_kin[2 * c + d] + in_coll[2 * c + d] + cl[kMass] * gd / at + wall[2 * c + d] +
                            sieve[2 * c + d] + inj[2 * c + d] + esc[2 * c + d];
        }
        mass_rate[c] = (fl[kFM] - fr[kFM] + fb[kFM] - ft[kFM]) / at;
      }
    }
    const Shape s1({sy, sx}, {"y", "x"}), s2({sy, sx, 2}, {"y", "x", "component"}, {"x", "y"}),
        s3({sy, sx, 3}, {"y", "x", "component"}, {"xx", "xy", "yy"});
    out.push_back(make_array("density", s1, rho, "mass/length^2", "rho", true));
    out.push_back(make_array("velocity", s2, u, "length/time", "mean velocity u = P / M (x, y)", true));
    out.push_back(make_array("sigma_kinetic", s3, sk, su, "kinetic stress -rho <dv_a dv_b> (xx, xy, yy)", true));
    out.push_back(make_array("sigma_collisional", s3, sc, su,
                             "collisional stress -(1/(A T)) sum w p_c,a r12_b (xx, xy, yy) (paper Eqs. 5-6)", true));
    out.push_back(
        make_array("sigma", s3, s, su, "stress sigma = kinetic + collisional (xx, xy, yy); compression < 0", true));
    out.push_back(
        make_array("momentum_flux", s3, flux, su, "total momentum flux Pi = rho u u - sigma (xx, xy, yy)", true));
    out.push_back(make_array("pressure", s1, pressure, su, "p = -(sigma_xx + sigma_yy)/2", true));
    out.push_back(make_array("div_sigma", s2, divs, du, "d_k sigma_ik (finite differences; i = x, y)", true));
    out.push_back(make_array("rho_g", s2, rhog, du, "rho g_i", true));
    out.push_back(make_array("div_convective", s2, divc, du, "d_k (rho u_i u_k)", true));
    out.push_back(make_array("balance", s2, bal, du,
                             "d_k sigma_ik + rho g_i - d_k(rho u_i u_k) + wall and sieve force density: zero in a "
                             "steady state (paper Eq. 4, Fig. 3c)",
                             true));
    out.push_back(make_array("dx_sigma_xy", s1, dxsxy, du, "d_x sigma_xy (the shear support of the weight)", true));
    out.push_back(make_array("dy_sigma_yy", s1, dysyy, du, "d_y sigma_yy (the pressure gradient)", true));
    out.push_back(make_array("inflow_kinetic", s2, in_kin, du,
                             "momentum carried into the cell by grains crossing its faces / (A T)", true));
    out.push_back(make_array("inflow_collisional", s2, in_coll, du,
                             "momentum carried into the cell by branch vectors crossing its faces / (A T)", true));
    out.push_back(make_array("wall_force", s2, wall, du, "wall impulses in the cell / (A T)", true));
    out.push_back(make_array("sieve_force", s2, sieve, du, "sieve impulses in the cell / (A T)", true));
    out.push_back(make_array("injection_rate", s2, inj, du, "momentum of injected grains / (A T)", true));
    out.push_back(make_array("escape_rate", s2, esc, du, "minus the momentum of escaping grains / (A T)", true));
    out.push_back(make_array(
        "momentum_rate", s2, rate, du,
        "sum of the inflows, gravity, walls, sieve, injection and escape = (P(end) - P(start)) / (A T) exactly", true));
    out.push_back(make_array("mass_inflow", s1, mass_rate, "mass/(length^2 time)",
                             "mass carried into the cell across its faces / (A T)", true));
    return d;
  }

  // Per row (its cells together): stresses and gradients, the hydrostatic
  // weight and the walls' support.
  void add_row_arrays(const Totals& t, const Gradients& d, std::vector<NamedArray>& out) const {
    const Grid& g = grid();
    const int nx = g.nx, ny = g.ny;
    const std::size_t sy = std::size_t(ny);
    const double T = t.duration(), at = g.cell_area() * T;
    const Vec2 grav = scene().gravity;
    const char* su = kStressUnit;
    const char* du = kForceDensityUnit;
    const std::vector<double>& dxsxy = d.dxsxy;
    // Rows: the cells of each row summed (x-averaged quantities).
    std::vector<Cell> rows(sy);
    std::vector<double> row_wall(sy);
    for (int iy = 0; iy < ny; ++iy) {
      double acc[kCellRecord] = {};
      double wall_y = 0.0;
      for (int ix = 0; ix < nx; ++ix) {
        const double* c = t.cell(g.cell(ix, iy));
        for (int q = 0; q < kCellRecord; ++q) acc[q] += c[q];
        wall_y += t.rare(g.cell(ix, iy))[kWallY];
      }
      rows[std::size_t(iy)] = derive(acc, at * nx);
      row_wall[std::size_t(iy)] = wall_y / (at * nx);
    }
    // The hydrostatic weight: the row average of -g_y M_above(y) / width, with
    // M_above(y) the mass above height y; exact (the first moment of the mass
    // inside the row is summed), so it equals row_sigma_yy in any column at
    // rest whose weight only the rows below carry.
    std::vector<double> rhyd(sy), rhres(sy);
    {
      std::vector<double> mt(sy, 0.0), my(sy, 0.0);
      for (int iy = 0; iy < ny; ++iy) {
        for (int ix = 0; ix < nx; ++ix) {
          const double* c = t.cell(g.cell(ix, iy));
          mt[std::size_t(iy)] += c[kMass];
          my[std::size_t(iy)] += c[kMy];
        }
      }
      const double width = g.x1 - g.x0;
      double above = 0.0;
      for (int iy = ny - 1; iy >= 0; --iy) {
        const std::size_t r = std::size_t(iy);
        const double inside = (my[r] - g.y_line(iy) * mt[r]) / g.hy();
        rhyd[r] = grav.y * (above + inside) / (T * width);
        above += mt[r];
      }
    }
    std::vector<double> rsyy(sy), rsxy(sy), rdy(sy), rdx(sy), rrhog(sy);
    for (int iy = 0; iy < ny; ++iy) {
      const std::size_t r = std::size_t(iy);
      rsyy[r] = rows[r].syy;
      rsxy[r] = rows[r].sxy;
      rrhog[r] = rows[r].rho * grav.y;
      Grid col = g;  // a one-column grid for d/dy of the row values
      col.nx = 1;
      rdy[r] = detail::ddy(col, 0, iy, [&](int, int b) { return rows[std::size_t(b)].syy; });
      double sum = 0.0;
      for (int ix = 0; ix < nx; ++ix) sum += dxsxy[std::size_t(g.cell(ix, iy))];
      rdx[r] = sum / nx;
      rhres[r] = rsyy[r] - rhyd[r];
    }
    const Shape r1({sy}, {"y"});
    out.push_back(make_array("row_sigma_yy", r1, rsyy, su, "sigma_yy of each row (all its cells together)", true));
    out.push_back(make_array("row_sigma_xy", r1, rsxy, su, "sigma_xy of each row", true));
    out.push_back(make_array("row_dy_sigma_yy", r1, rdy, du, "d_y of row_sigma_yy", true));
    out.push_back(make_array("row_dx_sigma_xy", r1, rdx, du, "mean over the row of d_x sigma_xy", true));
    out.push_back(make_array("row_rho_g", r1, rrhog, du, "rho g_y of each row", true));
    out.push_back(make_array("row_hydrostatic_sigma_yy", r1, rhyd, su,
                             "row average of g_y M_above(y) / width: sigma_yy of a column at rest carried from below",
                             true));
    out.push_back(
        make_array("row_hydrostatic_residual", r1, rhres, su,
                   "row_sigma_yy - row_hydrostatic_sigma_yy (in a chute: the weight carried by the side walls)", true));
    out.push_back(make_array("row_wall_force", r1, row_wall, du,
                             "y wall impulses of each row / (row area T): the walls' support", true));
  }

  // Across x at each slice, and the bulk means of each slice.
  void add_slice_arrays(const Totals& t, const Gradients& d, std::vector<NamedArray>& out) const {
    const Grid& g = grid();
    const int nx = g.nx;
    const std::size_t sx = std::size_t(nx);
    const double at = g.cell_area() * t.duration();
    const Vec2 grav = scene().gravity;
    const char* su = kStressUnit;
    const char* du = kForceDensityUnit;
    const std::vector<double>&bal = d.bal, &dxsxy = d.dxsxy, &dysyy = d.dysyy;
    // Slices across x.
    const std::size_t ns = config().slices.size();
    std::vector<double> ss(3 * ns * sx), sbal(2 * ns * sx), sdx(ns * sx), sdy(ns * sx), srhog(ns * sx);
    for (std::size_t k = 0; k < ns; ++k) {
      const std::vector<int> rws = slice_rows(k);
      for (int ix = 0; ix < nx; ++ix) {
        double acc[kCellRecord] = {};
        double a_dx = 0, a_dy = 0, a_b0 = 0, a_b1 = 0;
        for (int iy : rws) {
          const std::size_t c = std::size_t(g.cell(ix, iy));
          const double* cl = t.cell(int(c));
          for (int q = 0; q < kCellRecord; ++q) acc[q] += cl[q];
          a_dx += dxsxy[c];
          a_dy += dysyy[c];
          a_b0 += bal[2 * c];
          a_b1 += bal[2 * c + 1];
        }
        const double nr = double(rws.size());
        const Cell cc = derive(acc, at * nr);
        const std::size_t i = k * sx + std::size_t(ix);
        ss[3 * i] = cc.sxx, ss[3 * i + 1] = cc.sxy, ss[3 * i + 2] = cc.syy;
        sbal[2 * i] = a_b0 / nr, sbal[2 * i + 1] = a_b1 / nr;
        sdx[i] = a_dx / nr;
        sdy[i] = a_dy / nr;
        srhog[i] = cc.rho * grav.y;
      }
    }
    const Shape q1({ns, sx}, {"slice", "x"}), q2({ns, sx, 2}, {"slice", "x", "component"}, {"x", "y"}),
        q3({ns, sx, 3}, {"slice", "x", "component"}, {"xx", "xy", "yy"});
    out.push_back(make_array("slice_sigma", q3, ss, su, "sigma across x at each slice (paper Fig. 3a, 3b)", true));
    out.push_back(make_array("slice_balance", q2, sbal, du, "balance across x at each slice (paper Fig. 3c)", true));
    out.push_back(make_array("slice_dx_sigma_xy", q1, sdx, du, "d_x sigma_xy across x at each slice", true));
    out.push_back(make_array("slice_dy_sigma_yy", q1, sdy, du, "d_y sigma_yy across x at each slice", true));
    out.push_back(make_array("slice_rho_g", q1, srhog, du, "rho g_y across x at each slice", true));
    // Bulk means of each slice (columns more than kBulkMargin from the edges).
    const std::vector<int> bulk = bulk_columns();
    std::vector<double> bdx(ns, kNaN), bdy(ns, kNaN), brg(ns, kNaN), bsf(ns, kNaN);
    for (std::size_t k = 0; k < ns && !bulk.empty(); ++k) {
      double a_dx = 0, a_dy = 0, a_rg = 0;
      for (int ix : bulk) {
        const std::size_t i = k * sx + std::size_t(ix);
        a_dx += sdx[i], a_dy += sdy[i], a_rg += srhog[i];
      }
      const double nb = double(bulk.size());
      bdx[k] = a_dx / nb, bdy[k] = a_dy / nb, brg[k] = a_rg / nb;
      bsf[k] = brg[k] != 0.0 ? bdx[k] / -brg[k] : kNaN;
    }
    const Shape b1({ns}, {"slice"});
    out.push_back(make_array("slice_bulk_dx_sigma_xy", b1, bdx, du,
                             "d_x sigma_xy averaged over the bulk columns of each slice", true));
    out.push_back(make_array("slice_bulk_dy_sigma_yy", b1, bdy, du,
                             "d_y sigma_yy averaged over the bulk columns of each slice (paper: ~0.014)", true));
    out.push_back(
        make_array("slice_bulk_rho_g", b1, brg, du, "rho g_y averaged over the bulk columns of each slice", true));
    out.push_back(make_array("slice_bulk_shear_fraction", b1, bsf, "",
                             "bulk d_x sigma_xy / (-rho g_y): the share of the weight carried by shear", true));
  }
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(
    Stress, "stress",
    "stress tensor (kinetic + collisional, branch-vector split) and momentum balance per cell (Fig. 3a-c)")

std::unique_ptr<Estimator> make_stress(const Scene& scene, const StressConfig& config) {
  return std::make_unique<Stress>(scene, config);
}

std::string validate(const Scene& scene, const StressConfig& config) {
  return rule_violation(Stress::keys(), "stress", scene, config);
}

}  // namespace granular::estimators
