// fabric: the collision-direction bias (paper Fig. 3(b), right axis, and the
// factorisation of the stress tensor after Eq. 6). Every pair collision is
// shared between the cells its branch vector crosses with weight w (the
// fraction of the branch vector in the cell), and the cell sums
//   sum w, sum w q_a q_b, sum w (v1 - v2).q, sum w b, sum w b q_a q_b, ...
// with b = (p_c . q) |r12| (p_c = momentum transferred from grain 1 to grain 2:
// (1 + mu)/2 m (v1 - v2).q for equal masses). Then
//   sigma_ab            = -(1 / (A T)) sum w b q_a q_b          (direct)
//   sigma_factorised_ab = -f_c <b> <q_a q_b>,  f_c = sum w / (A T)
// so the paper's assumption (that (v1 - v2).q separates from q q in the
// average) is measured: their difference is -f_c cov(b, q_a q_b).
#include <Eigen/Dense>

#include <cmath>
#include <limits>
#include <numbers>

#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

enum : int { kW = 0, kQxx, kQxy, kQyy, kVn, kVn2, kB, kBxx, kBxy, kByy, kD, kMu, kGuarded, kRecord };

Layout fabric_layout() {
  Layout l;
  l.add("collisions", Site::kCell, 1, "", "sum over collisions of w (fraction of the branch vector in the cell)");
  l.add("qq", Site::kCell, 3, "", "sum w q_a q_b (xx, xy, yy)");
  l.add("vn", Site::kCell, 1, "length/time", "sum w (v1 - v2).q (normal approach speed, > 0)");
  l.add("vn2", Site::kCell, 1, "length^2/time^2", "sum w ((v1 - v2).q)^2");
  l.add("b", Site::kCell, 1, "mass length^2/time", "sum w b, b = (p_c . q) |r12|");
  l.add("bqq", Site::kCell, 3, "mass length^2/time", "sum w b q_a q_b (xx, xy, yy)");
  l.add("distance", Site::kCell, 1, "length", "sum w |r12|");
  l.add("restitution", Site::kCell, 1, "", "sum w mu (restitution used)");
  l.add("guarded", Site::kCell, 1, "", "sum w over the collisions the collapse model made elastic");
  return l;
}

struct Derived {
  double fc, qxx, qxy, qyy, vn, vn_rms, b, d, mu, guarded;
  double sxx, sxy, syy;  // direct collisional stress
  double fxx, fxy, fyy;  // factorised
  double angle, aniso;   // principal direction of <q q> [rad], lambda1 - lambda2
};

Derived derive(const double* s, double area, double duration) {
  Derived d{};
  const double at = area * duration;
  const double w = s[kW];
  d.fc = w / at;
  d.sxx = -s[kBxx] / at;
  d.sxy = -s[kBxy] / at;
  d.syy = -s[kByy] / at;
  if (w > 0.0) {
    d.qxx = s[kQxx] / w;
    d.qxy = s[kQxy] / w;
    d.qyy = s[kQyy] / w;
    d.vn = s[kVn] / w;
    d.vn_rms = std::sqrt(std::max(s[kVn2] / w, 0.0));
    d.b = s[kB] / w;
    d.d = s[kD] / w;
    d.mu = s[kMu] / w;
    d.guarded = s[kGuarded] / w;
    d.fxx = -d.fc * d.b * d.qxx;
    d.fxy = -d.fc * d.b * d.qxy;
    d.fyy = -d.fc * d.b * d.qyy;
    Eigen::Matrix2d m;
    m << d.qxx, d.qxy, d.qxy, d.qyy;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(m);
    const Eigen::Vector2d major = es.eigenvectors().col(1);  // largest eigenvalue last
    double a = std::atan2(major.y(), major.x());
    if (a >= 0.5 * std::numbers::pi) a -= std::numbers::pi;
    if (a < -0.5 * std::numbers::pi) a += std::numbers::pi;
    d.angle = a;
    d.aniso = es.eigenvalues()(1) - es.eigenvalues()(0);
  } else {
    d.qxx = d.qxy = d.qyy = d.vn = d.vn_rms = d.b = d.d = d.mu = d.guarded = kNaN;
    d.fxx = d.fxy = d.fyy = d.angle = d.aniso = kNaN;
  }
  return d;
}

class Fabric final : public Estimator {
 public:
  Fabric(const Scene& scene, const Options& options) : Fabric(scene, keys().parse("fabric", scene, options)) {}
  Fabric(const Scene& scene, const FabricConfig& config)
      : Estimator("fabric", scene, settled(keys(), "fabric", scene, config), fabric_layout()) {}

  static const OptionKeys<FabricConfig>& keys() {
    static const OptionKeys<FabricConfig> k({});  // the common keys only
    return k;
  }

  std::uint32_t needs() const override { return kNeedBranches; }

  void on_branch(const Branch& br, Sums& out) override {
    const PairCollision& e = *br.event;
    const Vec2 q = e.q;
    const double vn = dot(e.v1_before - e.v2_before, q);
    const double b = br.mass2 * dot(e.v2_after - e.v2_before, q) * e.distance;
    const double qxx = q.x * q.x, qxy = q.x * q.y, qyy = q.y * q.y;
    const double guarded = e.restitution != scene().mu ? 1.0 : 0.0;
    for (const BranchPiece& p : br.pieces) {
      double* c = out.cell(br.window, p.cell);
      const double w = p.w;
      c[kW] += w;
      c[kQxx] += w * qxx;
      c[kQxy] += w * qxy;
      c[kQyy] += w * qyy;
      c[kVn] += w * vn;
      c[kVn2] += w * vn * vn;
      c[kB] += w * b;
      c[kBxx] += w * b * qxx;
      c[kBxy] += w * b * qxy;
      c[kByy] += w * b * qyy;
      c[kD] += w * e.distance;
      c[kMu] += w * e.restitution;
      c[kGuarded] += w * guarded;
    }
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const Grid& g = grid();
    const std::size_t nx = std::size_t(g.nx), ny = std::size_t(g.ny), nc = nx * ny;
    const double T = t.duration();
    std::vector<double> fc(nc), qq(3 * nc), vn(nc), vnr(nc), b(nc), dist(nc), mu(nc), gd(nc), sig(3 * nc), fac(3 * nc),
        res(3 * nc), ang(nc), ani(nc);
    const auto fill = [](std::vector<double>& v, std::size_t i, double a, double b2, double c) {
      v[3 * i] = a;
      v[3 * i + 1] = b2;
      v[3 * i + 2] = c;
    };
    for (std::size_t c = 0; c < nc; ++c) {
      const Derived d = derive(t.cell(int(c)), g.cell_area(), T);
      fc[c] = d.fc;
      fill(qq, c, d.qxx, d.qxy, d.qyy);
      vn[c] = d.vn;
      vnr[c] = d.vn_rms;
      b[c] = d.b;
      dist[c] = d.d;
      mu[c] = d.mu;
      gd[c] = d.guarded;
      fill(sig, c, d.sxx, d.sxy, d.syy);
      fill(fac, c, d.fxx, d.fxy, d.fyy);
      fill(res, c, d.sxx - d.fxx, d.sxy - d.fxy, d.syy - d.fyy);
      ang[c] = d.angle;
      ani[c] = d.aniso;
    }
    std::vector<NamedArray> out = grid_arrays();
    const Shape s1({ny, nx}, {"y", "x"}), s3({ny, nx, 3}, {"y", "x", "component"}, {"xx", "xy", "yy"});
    out.push_back(make_array("collision_frequency", s1, fc, "1/(length^2 time)",
                             "f_c: collisions per unit area and time (each shared over the cells its branch crosses)",
                             true));
    out.push_back(
        make_array("q_q", s3, qq, "", "<q_a q_b> over collisions (xx, xy, yy): the collision-direction bias", true));
    out.push_back(
        make_array("normal_velocity", s1, vn, "length/time", "<(v1 - v2).q> before the collision (> 0)", true));
    out.push_back(make_array("normal_velocity_rms", s1, vnr, "length/time", "sqrt(<((v1 - v2).q)^2>)", true));
    out.push_back(make_array("impulse_moment", s1, b, "mass length^2/time",
                             "<b>, b = (p_c . q)|r12| = (1 + mu)/2 m (v1 - v2).q |r12| for equal masses", true));
    out.push_back(make_array("distance", s1, dist, "length", "<|r12|> (sum of radii)", true));
    out.push_back(make_array("restitution", s1, mu, "", "<mu> used (the collapse model may set 1)", true));
    out.push_back(make_array("guarded_fraction", s1, gd, "",
                             "fraction of the collisions the collapse model made elastic (restitution 1 instead of mu)",
                             true));
    out.push_back(make_array("sigma", s3, sig, "mass/time^2",
                             "collisional stress -(1/(A T)) sum w b q_a q_b (xx, xy, yy) (paper Eq. 6)", true));
    out.push_back(make_array("sigma_factorised", s3, fac, "mass/time^2",
                             "-f_c <b> <q_a q_b>: the paper's factorised form", true));
    out.push_back(make_array("factorisation_residual", s3, res, "mass/time^2",
                             "sigma - sigma_factorised = -f_c cov(b, q_a q_b)", true));
    out.push_back(make_array("fabric_angle", s1, ang, "rad",
                             "direction of the major axis of <q q> from +x, in [-pi/2, pi/2)", true));
    out.push_back(make_array("fabric_anisotropy", s1, ani, "", "lambda_max - lambda_min of <q q>", true));
    const std::size_t ns = config().slices.size();
    std::vector<double> sfc(ns * nx), sqq(3 * ns * nx), ssig(3 * ns * nx), sfac(3 * ns * nx), svn(ns * nx),
        sgd(ns * nx);
    for (std::size_t s = 0; s < ns; ++s) {
      const std::vector<int> rows = slice_rows(s);
      for (std::size_t ix = 0; ix < nx; ++ix) {
        double acc[kRecord] = {};
        for (int iy : rows) {
          const double* c = t.cell(g.cell(int(ix), iy));
          for (int q = 0; q < kRecord; ++q) acc[q] += c[q];
        }
        const Derived d = derive(acc, g.cell_area() * double(rows.size()), T);
        const std::size_t i = s * nx + ix;
        sfc[i] = d.fc;
        svn[i] = d.vn;
        sgd[i] = d.guarded;
        fill(sqq, i, d.qxx, d.qxy, d.qyy);
        fill(ssig, i, d.sxx, d.sxy, d.syy);
        fill(sfac, i, d.fxx, d.fxy, d.fyy);
      }
    }
    const Shape q1({ns, nx}, {"slice", "x"}), q3({ns, nx, 3}, {"slice", "x", "component"}, {"xx", "xy", "yy"});
    out.push_back(
        make_array("slice_collision_frequency", q1, sfc, "1/(length^2 time)", "f_c across x at each slice", true));
    out.push_back(make_array("slice_guarded_fraction", q1, sgd, "",
                             "fraction of collisions made elastic by the collapse model across x at each slice", true));
    out.push_back(
        make_array("slice_normal_velocity", q1, svn, "length/time", "<(v1 - v2).q> across x at each slice", true));
    out.push_back(
        make_array("slice_q_q", q3, sqq, "", "<q_a q_b> across x at each slice (paper Fig. 3b, right axis: xy)", true));
    out.push_back(
        make_array("slice_sigma", q3, ssig, "mass/time^2", "direct collisional stress across x at each slice", true));
    out.push_back(make_array("slice_sigma_factorised", q3, sfac, "mass/time^2",
                             "factorised stress across x at each slice", true));
    return out;
  }
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(Fabric, "fabric",
                            "collision-direction bias <q q>, f_c, <(v1-v2).q>, both sides of the stress factorisation")

std::unique_ptr<Estimator> make_fabric(const Scene& scene, const FabricConfig& config) {
  return std::make_unique<Fabric>(scene, config);
}

std::string validate(const Scene& scene, const FabricConfig& config) {
  return rule_violation(Fabric::keys(), "fabric", scene, config);
}

}  // namespace granular::estimators
