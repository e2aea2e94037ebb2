// sieve-impact: a plug-in estimator. At each floor hit of a sieve scene it
// adds up, per time window, the hits, the reflected hits and the impact speed
// |v_y| before the hit; its results are the reflected fraction (p of the
// scene, each hit being a Bernoulli(p) draw), the mean impact speed and the
// hit rate, each with block-averaged errors (<name>_err, _tau, _converged).
//
//   granular estimate run.h5 --plugin libsieve_impact.so --estimators sieve-impact --out r.h5
#include <granular/estimators/estimator.hpp>

#include <cmath>
#include <limits>

namespace {

using namespace granular;
using namespace granular::estimators;

enum : int { kHits = 0, kReflected, kSpeed };

Layout sieve_layout() {
  Layout l;
  l.add("hits", Site::kWindow, 1, "", "floor hits (reflected and escaped)");
  l.add("reflected", Site::kWindow, 1, "", "floor hits reflected");
  l.add("speed", Site::kWindow, 1, "length/time", "sum over floor hits of |v_y| before the hit");
  return l;
}

class SieveImpact final : public Estimator {
 public:
  SieveImpact(const Scene& scene, const Options& options)
      : Estimator("sieve-impact", scene, parse_common_only("sieve-impact", scene, options), sieve_layout()) {
    if (!scene.sieve) throw ConfigError("sieve-impact: the scene has no sieve (scene.sieve = false)");
  }

  std::uint32_t needs() const override { return kNeedPoints; }

  void on_point(const PointEvent& p, Sums& out) override {
    if (p.kind != PointKind::kSieveReflection && p.kind != PointKind::kEscape) return;
    double* w = out.window(p.window);
    w[kHits] += 1.0;
    if (p.kind == PointKind::kSieveReflection) w[kReflected] += 1.0;
    w[kSpeed] += std::abs(p.v_before.y);
  }

 protected:
  // A pure function of the totals: the framework's jackknife over windows
  // gives every statistical result its error bar.
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const double* w = t.window();
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double hits = w[kHits];
    std::vector<NamedArray> out;
    out.push_back(make_scalar("reflected_fraction", hits > 0 ? w[kReflected] / hits : nan, "",
                              "floor hits reflected / floor hits (the scene's p)", true));
    out.push_back(make_scalar("impact_speed", hits > 0 ? w[kSpeed] / hits : nan, "length/time",
                              "mean |v_y| of a grain hitting the floor", true));
    out.push_back(make_scalar("hit_rate", t.duration() > 0 ? hits / t.duration() : nan, "1/time",
                              "floor hits per unit time", true));
    return out;
  }
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(SieveImpact, "sieve-impact",
                            "floor hits: reflected fraction, impact speed, hit rate (a plug-in)")
