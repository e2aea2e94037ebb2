// granular — the event loop's reports: the messages a run ends with when it
// stops on inelastic collapse or on a stall (docs/extremes.md), members of
// Impl<kGravity, kPeriodic, kSieve> kept apart from the loop itself. Included
// by engine_impl.cpp after Impl's definition, inside its namespace.

// Inelastic collapse: grain i (last partner j) at shifted time t.
template <bool G, bool P, bool S>
void Impl<G, P, S>::collapse_report(RunResult& res, std::uint32_t i, std::uint32_t j, double t) {
  const double span = t - streak_start[i];
  const double rate = span > 0 ? static_cast<double>(streak[i]) / span : kInf;
  std::ostringstream os;
  os << "inelastic collapse at t = " << t_offset + t << ": grain " << grain_id[i] << " (last partner " << grain_id[j]
     << ") had " << streak[i] << " collisions in a row less than collisions.collapse_dt = " << scene.collapse_dt
     << " apart, ";
  if (span > 0) {
    os << "over " << span << " time units (rate " << rate << " per unit time)";
  } else {
    os << "all at the same instant (time no longer advances)";
  }
  if (scene.collapse_model == CollapseModel::kNone) {
    os << "; set collisions.collapse_model = \"tc\" (Luding & McNamara 1998) or \"threshold\" in " << scene.source;
  } else {
    os << " although collisions.collapse_model = \"" << collapse_model_name(scene.collapse_model) << "\" ("
       << scene.source << "): raise "
       << (scene.collapse_model == CollapseModel::kTC ? "collisions.tc" : "collisions.v_threshold")
       << ", or give the grains a way out (a sieve, an open floor)";
  }
  res.reason = StopReason::kCollapse;
  res.message = os.str();
  res.collapse_grains = {grain_id[i], grain_id[j]};
  res.collapse_rate = rate;
}

// A stall: the last dv velocity changes advanced the clock by dt (tau per
// change); names the grains with the most events in that window.
template <bool G, bool P, bool S>
void Impl<G, P, S>::stall_report(RunResult& res, const RunLimits& limits, std::uint64_t dv, double dt, double tau) {
  // The grains with the most velocity changes (collisions, wall and floor
  // hits) in the stalled window.
  const std::size_t n = grains.size();
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  auto hits = [&](std::uint32_t k) {
    return k < stall_ncoll0.size() ? grains[k].ncoll - stall_ncoll0[k] : grains[k].ncoll;
  };
  const std::size_t top = std::min<std::size_t>(5, n);
  std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(top), order.end(),
                    [&](std::uint32_t a, std::uint32_t b) {
                      return hits(a) > hits(b) || (hits(a) == hits(b) && grain_id[a] < grain_id[b]);
                    });
  std::ostringstream os;
  os.precision(4);
  os << "stalled at t = " << abs_time() << ": the last " << dv << " velocity changes ("
     << counters.collisions - stall_c0 << " pair collisions, the rest wall and floor hits) advanced the clock by " << dt
     << " (" << tau << " per velocity change, " << (dt > 0 ? static_cast<double>(dv) / dt : kInf) << " per unit time), "
     << (tau > 0 ? stall_ref / tau : kInf) << " times less than the largest earlier time per velocity change ("
     << stall_ref << "; the limit is a fall by 1/" << 1.0 / limits.stall_ratio
     << "); the grains with the most events in that window:";
  res.collapse_grains.clear();
  for (std::size_t k = 0; k < top; ++k) {
    if (k > 0 && hits(order[k]) == 0) break;  // grains with no event in the window are not named
    os << (k ? ", " : " ") << grain_id[order[k]] << " (" << hits(order[k]) << ")";
    res.collapse_grains.push_back(grain_id[order[k]]);
  }
  os << ". Hard disks cannot come to rest: a pile on a closed floor or in a box makes ever more collisions per "
        "unit time; give it a way out (a sieve with sieve.p < 1), a collapse model (collisions.collapse_model), or "
        "bound the run by --time ("
     << scene.source << ")";
  res.reason = StopReason::kStalled;
  res.message = os.str();
  res.collapse_rate = dt > 0 ? static_cast<double>(dv) / dt : kInf;
}
