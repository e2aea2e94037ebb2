// energy: dissipation, energy and heat fluxes, temperature gradient and the
// energy balance of the paper's Eq. 7 per cell (Fig. 3(d); definitions in
// docs/estimators.md).
//
// A collision changes the grains' kinetic energies by dE1, dE2 (from the
// engine's before/after velocities). It is booked as a transfer
// E_tr = (dE2 - dE1)/2 from grain 1 to grain 2 along the branch vector
// (through every face the branch crosses) plus a loss L = -(dE1 + dE2) shared
// equally by the two grains' cells. For equal masses
//   E_tr = (1 + mu)/4 m [(v1.q)^2 - (v2.q)^2],   L = (1 - mu^2)/4 m ((v1 - v2).q)^2,
// and E_tr r12 (|r12| = 2) is the paper's delta F = (1 + mu)/2 [(v1.q)^2 - (v2.q)^2] q.
//   F   = (1/(A T)) sum w E_tr r12                 collisional energy flux
//   I   = -(1/(A T)) sum over the cell's grains of L/2   (dissipation, <= 0 as in Eq. 7)
//   Q_c = F + sigma^c . u                          the paper's heat flux
//   q_k = J_kin - e u + sigma^k . u                kinetic heat flux (J_kin = <sum m v^2/2 v>)
//   Q   = Q_c + q_k
// and the paper's model Q = -kappa grad T with kappa = rho f_c (Fig. 3d): the
// paper writes -rho f_c (1/2) d_x <v^2>, read here as -rho nu d_x T with nu the
// collisions per grain per unit time and T the fluctuation part of <v^2>/2
// (the mean flow's part would point the other way).
// Eq. 7 per cell: 0 = -div Q + rho g.u + div(sigma.u) + I (- div(e u) + wall
// power at walls), and exactly over any window
//   E(end) - E(start) = inflow (grains + branches) + g.P - sum L/2 + walls + injected - escaped.
#include <cmath>
#include <limits>

#include "fields.hpp"
#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

enum : int { kMass = 0, kPx, kPy, kPxx, kPxy, kPyy, kKEx, kKEy, kCxx, kCxy, kCyy, kFx, kFy, kLoss, kW, kCellRecord };
// Rare-cell record (walls, sieve, injections, escapes).
enum : int { kWallE = 0, kInjE, kEscE, kRestE, kRareRecord };
enum : int { kFKin = 0, kFColl, kFaceRecord };

Layout energy_layout() {
  Layout l;
  l.add("mass_time", Site::kCell, 1, "mass time", "integral over time of the grains' mass in the cell");
  l.add("momentum_time", Site::kCell, 2, "mass length", "integral over time of sum m v");
  l.add("momentum_flux_time", Site::kCell, 3, "mass length^2/time", "integral over time of sum m v_a v_b (xx, xy, yy)");
  l.add("kinetic_energy_flux_time", Site::kCell, 2, "mass length^3/time^2", "integral over time of sum (m |v|^2/2) v");
  l.add("collisional_virial", Site::kCell, 3, "mass length^2/time", "sum w p_c,a r12_b (xx, xy, yy)");
  l.add("energy_transfer", Site::kCell, 2, "mass length^3/time^2", "sum w E_tr r12");
  l.add("loss", Site::kCell, 1, "mass length^2/time^2", "sum of L/2 over the collisions of the cell's grains");
  l.add("collisions", Site::kCell, 1, "", "sum over collisions of w");
  l.add("wall_work", Site::kRareCell, 1, "mass length^2/time^2",
        "kinetic energy change at walls and sieve reflections");
  l.add("injected_energy", Site::kRareCell, 1, "mass length^2/time^2", "kinetic energy of grains injected");
  l.add("escaped_energy", Site::kRareCell, 1, "mass length^2/time^2", "kinetic energy of grains escaping");
  l.add("rest_energy", Site::kRareCell, 1, "mass length^2/time^2",
        "kinetic energy of grains falling asleep (removed by the resting-grain model)", true);
  for (Site s : {Site::kXFace, Site::kYFace}) {
    const std::string pre = s == Site::kXFace ? "xface_" : "yface_";
    l.add(pre + "kinetic", s, 1, "mass length^2/time^2", "sum of dir m |v|^2/2 over grains crossing");
    l.add(pre + "collisional", s, 1, "mass length^2/time^2", "sum of dir E_tr over branch vectors crossing");
  }
  return l;
}

struct Cell {
  double rho = kNaN, ux = kNaN, uy = kNaN, v2 = kNaN, temp = kNaN;
  double kxx = 0, kxy = 0, kyy = 0, cxx = 0, cxy = 0, cyy = 0;
  double e = 0, jx = 0, jy = 0, fx = 0, fy = 0, dis = 0, fc = 0;
  // derived fluxes
  double qcx = kNaN, qcy = kNaN, qkx = kNaN, qky = kNaN, qx = kNaN, qy = kNaN;
  double svx = kNaN, svy = kNaN;  // (sigma . u)_k = sigma_ki u_i
  double eux = kNaN, euy = kNaN;  // e u
};

Cell derive(const double* s, double at) {
  Cell c;
  c.rho = s[kMass] / at;
  c.cxx = -s[kCxx] / at, c.cxy = -s[kCxy] / at, c.cyy = -s[kCyy] / at;
  c.e = 0.5 * (s[kPxx] + s[kPyy]) / at;  // int sum m |v|^2/2 = trace / 2
  c.jx = s[kKEx] / at, c.jy = s[kKEy] / at;
  c.fx = s[kFx] / at, c.fy = s[kFy] / at;
  c.dis = -s[kLoss] / at;
  c.fc = s[kW] / at;
  if (s[kMass] > 0.0) {
    const double m = s[kMass];
    c.ux = s[kPx] / m, c.uy = s[kPy] / m;
    c.kxx = -(s[kPxx] - s[kPx] * s[kPx] / m) / at;
    c.kxy = -(s[kPxy] - s[kPx] * s[kPy] / m) / at;
    c.kyy = -(s[kPyy] - s[kPy] * s[kPy] / m) / at;
    c.v2 = (s[kPxx] + s[kPyy]) / m;
    c.temp = 0.5 * (s[kPxx] / m + s[kPyy] / m - c.uy * c.uy);  // the paper's T
    const double scx = c.cxx * c.ux + c.cxy * c.uy, scy = c.cxy * c.ux + c.cyy * c.uy;
    const double skx = c.kxx * c.ux + c.kxy * c.uy, sky = c.kxy * c.ux + c.kyy * c.uy;
    c.qcx = c.fx + scx, c.qcy = c.fy + scy;
    c.eux = c.e * c.ux, c.euy = c.e * c.uy;
    c.qkx = c.jx - c.eux + skx, c.qky = c.jy - c.euy + sky;
    c.qx = c.qcx + c.qkx, c.qy = c.qcy + c.qky;
    c.svx = scx + skx, c.svy = scy + sky;
  }
  return c;
}

class Energy final : public Estimator {
 public:
  Energy(const Scene& scene, const Options& options) : Energy(scene, keys().parse("energy", scene, options)) {}
  Energy(const Scene& scene, const EnergyConfig& config)
      : Estimator("energy", scene, settled(keys(), "energy", scene, config), energy_layout()) {}

  static const OptionKeys<EnergyConfig>& keys() {
    static const OptionKeys<EnergyConfig> k({});  // the common keys only
    return k;
  }

  std::uint32_t needs() const override { return kNeedFlights | kNeedBranches | kNeedPoints | kNeedEnergyFlux; }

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
      c[kKEx] += m * p.ikev.x;
      c[kKEy] += m * p.ikev.y;
    }
    for (const FaceCrossing& x : f.crossings) {
      double* r = x.axis == Axis::kX ? out.xface(f.window, x.face) : out.yface(f.window, x.face);
      r[kFKin] += x.dir * 0.5 * m * dot(x.v, x.v);
    }
  }

  void on_branch(const Branch& b, Sums& out) override {
    const PairCollision& e = *b.event;
    const double de1 = 0.5 * b.mass1 * (norm2(e.v1_after) - norm2(e.v1_before));
    const double de2 = 0.5 * b.mass2 * (norm2(e.v2_after) - norm2(e.v2_before));
    const double etr = 0.5 * (de2 - de1), loss = -(de1 + de2);
    const Vec2 pc = b.mass2 * (e.v2_after - e.v2_before);
    const Vec2 r = b.r12;
    const double txx = pc.x * r.x, txy = 0.5 * (pc.x * r.y + pc.y * r.x), tyy = pc.y * r.y;
    for (const BranchPiece& p : b.pieces) {
      double* c = out.cell(b.window, p.cell);
      c[kCxx] += p.w * txx;
      c[kCxy] += p.w * txy;
      c[kCyy] += p.w * tyy;
      c[kFx] += p.w * etr * r.x;
      c[kFy] += p.w * etr * r.y;
      c[kW] += p.w;
    }
    if (b.cell1 == b.cell2) {
      if (b.cell1 >= 0) out.cell(b.window, b.cell1)[kLoss] += loss;
    } else {
      if (b.cell1 >= 0) out.cell(b.window, b.cell1)[kLoss] += 0.5 * loss;
      if (b.cell2 >= 0) out.cell(b.window, b.cell2)[kLoss] += 0.5 * loss;
    }
    for (const FaceCrossing& x : b.crossings) {
      double* f = x.axis == Axis::kX ? out.xface(b.window, x.face) : out.yface(b.window, x.face);
      f[kFColl] += x.dir * etr;
    }
  }

  void on_point(const PointEvent& p, Sums& out) override {
    if (p.cell < 0) return;
    double* c = out.rare(p.window, p.cell);
    const double eb = 0.5 * p.mass * norm2(p.v_before), ea = 0.5 * p.mass * norm2(p.v_after);
    switch (p.kind) {
      case PointKind::kWall:
      case PointKind::kSieveReflection:
        c[kWallE] += ea - eb;
        break;
      case PointKind::kInjection:
        c[kInjE] += ea;
        break;
      case PointKind::kEscape:
        c[kEscE] += eb;
        break;
      case PointKind::kSleep:
        c[kRestE] += eb;
        break;
      case PointKind::kWake:  // from rest: no kinetic energy changes
        break;
    }
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const Grid& g = grid();
    const int nx = g.nx, ny = g.ny;
    const std::size_t nc = std::size_t(nx) * ny;
    const double T = t.duration(), A = g.cell_area(), at = A * T;
    const Vec2 grav = scene().gravity;
    std::vector<Cell> cells(nc);
    for (std::size_t c = 0; c < nc; ++c) cells[c] = derive(t.cell(int(c)), at);
    const auto C = [&](int ix, int iy) -> const Cell& { return cells[std::size_t(g.cell(ix, iy))]; };
    std::vector<double> temp(nc), gradT(2 * nc), dis(nc), fc(nc), rhofc(nc), F(2 * nc), Qc(2 * nc), qk(2 * nc),
        Q(2 * nc), e(nc), fourier(2 * nc), divQ(nc), wg(nc), dsv(nc), deu(nc), wallp(nc), res(nc), rate(nc), sink(nc),
        rate_grain(nc), rho_nu(nc);
    for (int iy = 0; iy < ny; ++iy) {
      for (int ix = 0; ix < nx; ++ix) {
        const std::size_t c = std::size_t(g.cell(ix, iy));
        const Cell& k = cells[c];
        const double* cl = t.cell(int(c));
        const double* rc = t.rare(int(c));
        temp[c] = k.temp;
        gradT[2 * c] = detail::ddx(g, ix, iy, [&](int a, int b) { return C(a, b).temp; });
        gradT[2 * c + 1] = detail::ddy(g, ix, iy, [&](int a, int b) { return C(a, b).temp; });
        dis[c] = k.dis;
        fc[c] = k.fc;
        rhofc[c] = k.rho * k.fc;
        F[2 * c] = k.fx, F[2 * c + 1] = k.fy;
        Qc[2 * c] = k.qcx, Qc[2 * c + 1] = k.qcy;
        qk[2 * c] = k.qkx, qk[2 * c + 1] = k.qky;
        Q[2 * c] = k.qx, Q[2 * c + 1] = k.qy;
        e[c] = k.e;
        // The paper's "(1/2) d_x <v^2>" is read as d_x T: the mean flow's
        // own v_y^2 would make heat run from the centre to the walls, against
        // the measured Q (heat made in the shear zones flows inwards).
        // nu: collisions per grain per unit time (each collision involves two
        // grains), the reading of the paper's f_c that makes rho f_c a
        // conductivity up to a squared length of order one.
        const double nu = k.rho > 0 ? 2.0 * k.fc * scene().mass / k.rho : kNaN;
        rate_grain[c] = nu;
        rho_nu[c] = k.rho * nu;
        fourier[2 * c] = -k.rho * nu * gradT[2 * c];
        fourier[2 * c + 1] = -k.rho * nu * gradT[2 * c + 1];
        divQ[c] = -(detail::ddx(g, ix, iy, [&](int a, int b) { return C(a, b).qx; }) +
                    detail::ddy(g, ix, iy, [&](int a, int b) { return C(a, b).qy; }));
        wg[c] = k.rho * (grav.x * k.ux + grav.y * k.uy);
        dsv[c] = detail::ddx(g, ix, iy, [&](int a, int b) { return C(a, b).svx; }) +
                 detail::ddy(g, ix, iy, [&](int a, int b) { return C(a, b).svy; });
        deu[c] = -(detail::ddx(g, ix, iy, [&](int a, int b) { return C(a, b).eux; }) +
                   detail::ddy(g, ix, iy, [&](int a, int b) { return C(a, b).euy; }));
        wallp[c] = rc[kWallE] / at;
        res[c] = divQ[c] + wg[c] + dsv[c] + dis[c] + deu[c] + wallp[c];
        const double* fl = t.xface(detail::left_face(g, ix, iy));
        const double* fr = t.xface(detail::right_face(g, ix, iy));
        const double* fb = t.yface(detail::bottom_face(g, ix, iy));
        const double* ft = t.yface(detail::top_face(g, ix, iy));
        const double in =
            fl[kFKin] - fr[kFKin] + fb[kFKin] - ft[kFKin] + fl[kFColl] - fr[kFColl] + fb[kFColl] - ft[kFColl];
        sink[c] = -rc[kRestE] / at;
        rate[c] =
            (in + grav.x * cl[kPx] + grav.y * cl[kPy] - cl[kLoss] + rc[kWallE] + rc[kInjE] - rc[kEscE] - rc[kRestE]) /
            at;
      }
    }
    std::vector<NamedArray> out = grid_arrays();
    const std::size_t sx = std::size_t(nx), sy = std::size_t(ny);
    const Shape s1({sy, sx}, {"y", "x"}), s2({sy, sx, 2}, {"y", "x", "component"}, {"x", "y"});
    const char* fu = "mass length/time^3";  // energy flux in 2-D: energy / (length time)
    const char* pu = "mass/time^3";         // power per area
    out.push_back(
        make_array("temperature", s1, temp, "length^2/time^2", "T = (<v_x^2> + <(v_y - <v_y>)^2>)/2 (paper)", true));
    out.push_back(make_array("temperature_gradient", s2, gradT, "length/time^2", "grad T (finite differences)", true));
    out.push_back(make_array("dissipation", s1, dis, pu, "I = -(1/(A T)) sum L/2 (<= 0; paper Eq. 7)", true));
    out.push_back(
        make_array("collision_frequency", s1, fc, "1/(length^2 time)", "f_c per unit area (branch-weighted)", true));
    out.push_back(make_array("rho_fc", s1, rhofc, "mass/(length^4 time)", "rho f_c with f_c per unit area", true));
    out.push_back(make_array("collision_rate_per_grain", s1, rate_grain, "1/time",
                             "nu = 2 f_c m / rho: collisions per grain per unit time", true));
    out.push_back(make_array("rho_nu", s1, rho_nu, "mass/(length^2 time)",
                             "rho nu: the paper's conductivity kappa = rho f_c with f_c per grain", true));
    out.push_back(
        make_array("energy_flux_collisional", s2, F, fu, "F = (1/(A T)) sum w E_tr r12 (paper: delta F)", true));
    out.push_back(make_array("heat_flux_collisional", s2, Qc, fu, "Q_c = F + sigma^c . u (the paper's Q)", true));
    out.push_back(make_array("heat_flux_kinetic", s2, qk, fu, "q_k = J_kin - e u + sigma^k . u", true));
    out.push_back(make_array("heat_flux", s2, Q, fu, "Q = Q_c + q_k", true));
    out.push_back(make_array("kinetic_energy_density", s1, e, "mass/time^2", "e = <sum m |v|^2/2> per area", true));
    out.push_back(make_array(
        "fourier_paper", s2, fourier, fu,
        "-rho nu grad T: the paper's model Q = -kappa grad T, kappa = rho f_c (f_c per grain; Fig. 3d, dotted)", true));
    out.push_back(make_array("eq7_div_heat_flux", s1, divQ, pu, "-div Q", true));
    out.push_back(make_array("eq7_gravity_work", s1, wg, pu, "rho g . u", true));
    out.push_back(make_array("eq7_stress_work", s1, dsv, pu, "div(sigma . u)", true));
    out.push_back(make_array("eq7_convection", s1, deu, pu, "-div(e u) (zero in the paper's steady chute)", true));
    out.push_back(
        make_array("eq7_wall_power", s1, wallp, pu, "kinetic energy given by walls (<= 0) per area and time", true));
    out.push_back(make_array(
        "eq7_residual", s1, res, pu,
        "-div Q + rho g.u + div(sigma.u) + I - div(e u) + wall power: zero in a steady state (Eq. 7)", true));
    out.push_back(make_array("rest_sink", s1, sink, pu,
                             "-(kinetic energy of grains falling asleep) per area and time (<= 0; 0 without rest)",
                             true));
    out.push_back(make_array("energy_rate", s1, rate, pu,
                             "inflow + g.P - losses + walls + injected - escaped - put to rest, / (A T) = "
                             "(E(end) - E(start)) / (A T) exactly",
                             true));
    const std::size_t ns = config().slices.size();
    std::vector<double> sq(2 * ns * sx), sqc(2 * ns * sx), sf(2 * ns * sx), st(ns * sx), sgt(ns * sx), sd(ns * sx),
        srf(ns * sx);
    for (std::size_t k = 0; k < ns; ++k) {
      const std::vector<int> rws = slice_rows(k);
      for (int ix = 0; ix < nx; ++ix) {
        const std::size_t i = k * sx + std::size_t(ix);
        double acc[kCellRecord] = {};
        double a_f0 = 0, a_f1 = 0, a_gt = 0;
        for (int iy : rws) {
          const std::size_t c = std::size_t(g.cell(ix, iy));
          const double* cl = t.cell(int(c));
          for (int q = 0; q < kCellRecord; ++q) acc[q] += cl[q];
          a_f0 += fourier[2 * c];
          a_f1 += fourier[2 * c + 1];
          a_gt += gradT[2 * c];
        }
        const double nr = double(rws.size());
        const Cell cc = derive(acc, at * nr);
        sq[2 * i] = cc.qx, sq[2 * i + 1] = cc.qy;
        sqc[2 * i] = cc.qcx, sqc[2 * i + 1] = cc.qcy;
        sf[2 * i] = a_f0 / nr, sf[2 * i + 1] = a_f1 / nr;
        st[i] = cc.temp;
        sgt[i] = a_gt / nr;
        sd[i] = cc.dis;
        srf[i] = 2.0 * cc.fc * scene().mass;  // rho nu = 2 m f_c
      }
    }
    const Shape q1({ns, sx}, {"slice", "x"}), q2({ns, sx, 2}, {"slice", "x", "component"}, {"x", "y"});
    out.push_back(make_array("slice_heat_flux", q2, sq, fu, "Q across x at each slice", true));
    out.push_back(make_array("slice_heat_flux_collisional", q2, sqc, fu,
                             "Q_c across x at each slice (paper Fig. 3d, solid)", true));
    out.push_back(
        make_array("slice_fourier_paper", q2, sf, fu, "-rho nu grad T across x (paper Fig. 3d, dotted)", true));
    out.push_back(make_array("slice_temperature", q1, st, "length^2/time^2", "T across x at each slice", true));
    out.push_back(
        make_array("slice_temperature_gradient_x", q1, sgt, "length/time^2", "d_x T across x at each slice", true));
    out.push_back(make_array("slice_dissipation", q1, sd, pu, "I across x at each slice", true));
    out.push_back(make_array("slice_rho_nu", q1, srf, "mass/(length^2 time)", "rho nu across x at each slice", true));
    return out;
  }
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(
    Energy, "energy",
    "dissipation I, energy flux F, heat flux Q = F + sigma.v, grad T, Eq. 7 balance per cell (Fig. 3d)")

std::unique_ptr<Estimator> make_energy(const Scene& scene, const EnergyConfig& config) {
  return std::make_unique<Energy>(scene, config);
}

std::string validate(const Scene& scene, const EnergyConfig& config) {
  return rule_violation(Energy::keys(), "energy", scene, config);
}

}  // namespace granular::estimators
