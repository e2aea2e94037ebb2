// granular — resting grains in the event loop (Scene::rest; docs/physics.md
// "Grains at rest"): the members of Impl<kGravity, kPeriodic, kSieve> that
// put grains to sleep, wake them and bounce awake grains off them. Included
// by engine_impl.cpp after Impl's definition, inside its namespace; nothing
// here runs unless the scene has rest.enabled = true.
//
// A resting grain is a fixed obstacle: velocity 0, no gravity (gravity_factor 0), no
// pending event. Awake grains predict their contacts with it exactly (their
// motion relative to it is a parabola: obstacle_contact_time); a contact is a
// bounce off an immovable disk (hit_resting) or wakes it.

// The floor holds grains up unless grains can fall through it (a sieve with p < 1).
template <bool G, bool P, bool S>
bool Impl<G, P, S>::floor_closed() const {
  if constexpr (S) {
    return scene.p >= 1.0;
  } else {
    return true;
  }
}

template <bool G, bool P, bool S>
template <typename F>
void Impl<G, P, S>::for_neighbours(std::uint32_t i, F&& f) const {
  for_cells(grains[i].cell, 0, 0, [&](std::uint32_t cell) {
    const std::uint32_t b = cells.find(cell);
    const std::uint32_t* m = cells.block_members(b);
    for (std::uint32_t k = 0; k < cells.block_count(b); ++k) {
      if (m[k] != i) f(m[k]);
    }
  });
}

// Contact time (absolute on the shifted clock) of awake grain a, at its local
// time, with resting grain j, if earlier than `before`; kInf otherwise.
template <bool G, bool P, bool S>
double Impl<G, P, S>::obstacle_time(const detail::Grain& a, std::uint32_t j, double before) const {
  const detail::Grain& b = grains[j];
  double px = b.x - a.x, py = b.y - a.y;
  wrap(px, py);
  const double tau = detail::obstacle_contact_time(px, py, a.vx, a.vy, gx(), gy(), a.r + b.r, before - a.t);
  return tau == kInf ? kInf : a.t + tau;
}

// The resting members of block blk as obstacles for grain i (at its local time).
template <bool G, bool P, bool S>
void Impl<G, P, S>::scan_resting(std::uint32_t i, std::uint32_t blk, double& best, std::uint32_t& partner) const {
  const std::uint32_t* m = cells.block_members(blk);
  const std::uint32_t n = cells.block_count(blk);
  for (std::uint32_t k = 0; k < n; ++k) {
    const std::uint32_t j = m[k];
    if (j == i || gravity_factor[j] != 0.0) continue;
    const double t = obstacle_time(grains[i], j, best);
    if (t < best || (t == best && j < partner && t < kInf)) {
      best = t;
      partner = j;
    }
  }
}

// Whether grain i (its state at its local time) is held in frictionless
// equilibrium by static supports: faces, resting grains and the awake grains
// `with` accepts (a cluster falling asleep together), each within rest.gap
// (SupportCone).
template <bool G, bool P, bool S>
template <typename With>
bool Impl<G, P, S>::supported(std::uint32_t i, With&& with) const {
  const Grain& a = grains[i];
  const double gn = std::hypot(gx(), gy());
  detail::SupportCone cone(-gx() / gn, -gy() / gn);
  const double tol = scene.rest_gap;
  if constexpr (!P) {
    const double half = 0.5 * scene.width;
    if (a.x - a.r + half <= tol) cone.add(1.0, 0.0);
    if (half - a.r - a.x <= tol) cone.add(-1.0, 0.0);
    if (scene.height - a.r - a.y <= tol) cone.add(0.0, -1.0);
    if (a.y - a.r <= tol && floor_closed()) cone.add(0.0, 1.0);
  }
  for_neighbours(i, [&](std::uint32_t j) {
    if (gravity_factor[j] != 0.0 && !with(j)) return;
    const Grain& b = grains[j];
    double dx = a.x - b.x, dy = a.y - b.y;
    wrap(dx, dy);
    const double dist = std::sqrt(dx * dx + dy * dy);
    if (dist - (a.r + b.r) <= tol) cone.add(dx / dist, dy / dist);
  });
  return cone.holds();
}

// The grains that fall asleep with grain i at T (in c), or false. Grains in a
// packing rarely rest on resting grains alone: they lean on slow neighbours
// that lean on them. Starting from {i}, every member that static supports and
// the other members do not hold adds its slow awake contacts (|v| < v_sleep,
// within rest.gap at T, not more than 30 degrees above it; advanced to T);
// the cluster sleeps when every member is held, and not when a member that is
// not held has no slow contact left to add, or past kMaxCluster grains.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::grow_cluster(std::uint32_t i, double T, std::vector<std::uint32_t>& c) {
  c.assign(1, i);
  auto member = [&](std::uint32_t j) { return std::find(c.begin(), c.end(), j) != c.end(); };
  const double vs2 = scene.rest_v_sleep * scene.rest_v_sleep;
  const double gn = std::hypot(gx(), gy());
  for (;;) {
    bool all = true;
    const std::size_t n = c.size();
    for (std::size_t m = 0; m < n; ++m) {
      const std::uint32_t k = c[m];
      if (supported(k, member)) continue;
      all = false;
      const Grain& a = grains[k];
      bool added = false;
      for_neighbours(k, [&](std::uint32_t j) {
        if (gravity_factor[j] == 0.0 || member(j) || c.size() > kMaxCluster || grains[j].cell == detail::kParked)
          return;
        Vec2 r, v;
        extrapolate(j, T, r, v);
        if (!(v.x * v.x + v.y * v.y < vs2)) return;
        double dx = r.x - a.x, dy = r.y - a.y;  // from k to j
        wrap(dx, dy);
        const double dist = std::sqrt(dx * dx + dy * dy);
        if (dist - (a.r + grains[j].r) > scene.rest_gap) return;
        if (-(dx * gx() + dy * gy()) > 0.5 * dist * gn) return;  // more than 30 degrees above k
        advance(grains[j], T);
        c.push_back(j);
        added = true;
      });
      if (!added) return false;
    }
    if (all) return true;
    if (c.size() > kMaxCluster) return false;
  }
}

// After an event that changed awake grain i's velocity (its state at T): it
// falls asleep when it is calm at this event and at each of its events for
// rest.t_sleep, and held up (grow_cluster). Calm: |v| < v_sleep, or a gentle
// bounce (still = true: the event was a bounce off something static, a face
// or a resting grain, and |v| < v_wake after it) that follows another calm
// event: faces reflect the normal velocity elastically, so a grain hopping
// alone on the floor would otherwise keep its speed forever. Returns whether
// it fell asleep.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::try_sleep(std::uint32_t i, double T, bool still) {
  const Grain& a = grains[i];
  if (gravity_factor[i] == 0.0) return true;
  const double v2 = a.vx * a.vx + a.vy * a.vy;
  const bool slow = v2 < scene.rest_v_sleep * scene.rest_v_sleep;
  const bool gentle = still && v2 < scene.rest_v_wake * scene.rest_v_wake;
  if (!slow && !gentle) {
    rest_since[i] = kInf;
    return false;
  }
  const bool first = rest_since[i] == kInf;
  if (first) rest_since[i] = T;
  if (!slow && first) return false;  // a gentle bounce counts from the second calm event on
  if (scene.rest_t_sleep > 0.0 && T - rest_since[i] < scene.rest_t_sleep) return false;
  if (!grow_cluster(i, T, cluster_)) return false;
  for (const std::uint32_t k : cluster_) fall_asleep(k, T);
  return true;
}

template <bool G, bool P, bool S>
void Impl<G, P, S>::fall_asleep(std::uint32_t i, double T) {
  Grain& a = grains[i];
  counters.energy_removed_by_rest += 0.5 * scene.mass * (a.vx * a.vx + a.vy * a.vy);
  emit_rest(i, T, true);
  a.vx = 0.0;
  a.vy = 0.0;
  a.t = T;
  ++a.ncoll;  // every prediction against its old trajectory is stale
  gravity_factor[i] = 0.0;
  rest_since[i] = T;
  ++sleeping;
  ++counters.rest_sleeps;
  t_last[i] = -kInf;
  streak[i] = 0;
  Pending& e = pending[i];
  e.t_pair = kInf;
  e.t_bound = kInf;
  e.partner = i;
  e.partner_ncoll = a.ncoll;
  e.bound = detail::kAsleep;
  heap.update(i, kInf);
  // A resting grain predicts nothing, so the awake grains around it must see
  // it: each takes its contact with it if that is its earliest pair event.
  for_neighbours(i, [&](std::uint32_t j) {
    if (gravity_factor[j] == 0.0 || grains[j].cell == detail::kParked) return;
    Pending& ej = pending[j];
    // From j's state at T: before T the obstacle was not there.
    Grain aj = grains[j];
    Vec2 r, v;
    extrapolate(j, T, r, v);
    aj.x = r.x;
    aj.y = r.y;
    aj.vx = v.x;
    aj.vy = v.y;
    aj.t = T;
    const double t = obstacle_time(aj, i, ej.t_pair);
    if (t < ej.t_pair) {
      ej.t_pair = t;
      ej.partner = i;
      ej.partner_ncoll = a.ncoll;
      reschedule(j);
    }
  });
}

// Wakes resting grain j at T and, through contacts, every resting grain it
// may support (a resting neighbour within rest.gap not more than 30 degrees
// below it), then predicts their events. A woken grain starts from rest where
// it lay; against a support it is not stable on it then slides off in hops
// (hit_resting's smallest rebound, rest.v_min).
template <bool G, bool P, bool S>
void Impl<G, P, S>::wake(std::uint32_t j, double T) {
  const double gmag = std::hypot(gx(), gy());
  const double w = scene.mass * gmag;
  const double ux = -gx(), uy = -gy();
  std::vector<std::uint32_t> woken{j};
  auto wake_one = [&](std::uint32_t k) {
    gravity_factor[k] = 1.0;
    --sleeping;
    ++counters.rest_wakes;
    counters.rest_load_impulse += w * (T - rest_since[k]);
    rest_since[k] = kInf;
    grains[k].t = T;
    ++grains[k].ncoll;
    emit_rest(k, T, false);
  };
  wake_one(j);
  for (std::size_t n = 0; n < woken.size(); ++n) {
    const std::uint32_t k = woken[n];
    const Grain& a = grains[k];
    for_neighbours(k, [&](std::uint32_t m) {
      if (gravity_factor[m] != 0.0) return;
      const Grain& b = grains[m];
      double dx = b.x - a.x, dy = b.y - a.y;
      wrap(dx, dy);
      const double dist = std::sqrt(dx * dx + dy * dy);
      if (dist - (a.r + b.r) > scene.rest_gap || dx * ux + dy * uy < -0.5 * dist * gmag) return;
      wake_one(m);
      woken.push_back(m);
    });
  }
  for (const std::uint32_t k : woken) predict_all(k);
}

// The smallest rebound off an obstacle: a normal speed out below rest.v_min
// is raised to it (energy added counted). Returns the speed out.
template <bool G, bool P, bool S>
double Impl<G, P, S>::rebound_speed(double out) {
  if (out >= scene.rest_v_min) return out;
  ++counters.rest_kicks;
  counters.energy_added_by_rest += 0.5 * scene.mass * (scene.rest_v_min * scene.rest_v_min - out * out);
  return scene.rest_v_min;
}

// After a face (wall, floor, sieve reflection) reflected grain i: its normal
// speed away from the face is at least rest.v_min (a grain at rest on a face
// it is pressed into would otherwise be reflected at zero speed forever).
template <bool G, bool P, bool S>
void Impl<G, P, S>::rest_face_rebound(std::uint32_t i, std::uint8_t kind) {
  Grain& a = grains[i];
  switch (kind) {
    case detail::kWallLeft:
      a.vx = rebound_speed(a.vx);
      break;
    case detail::kWallRight:
      a.vx = -rebound_speed(-a.vx);
      break;
    case detail::kFloor:
      a.vy = rebound_speed(a.vy);
      break;
    case detail::kCeiling:
      a.vy = -rebound_speed(-a.vy);
      break;
    default:
      break;
  }
}

// Whether awake grain i, touching resting grain j along q (unit, from i to
// j), touches another fixed obstacle (a resting grain or a face) on the
// opposite side, within kWedgeGap of contact and within 8 degrees of -q: a
// slot exactly one diameter wide (a monodisperse pile makes them), where
// bounces off the two would follow each other at zero gap without end.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::wedged(std::uint32_t i, std::uint32_t j, double qx, double qy) const {
  constexpr double kWedgeGap = 1e-9, kOpposite = -0.99;
  const Grain& a = grains[i];
  if constexpr (!P) {
    const double half = 0.5 * scene.width, tol = kWedgeGap * a.r;
    if (a.x - a.r + half <= tol && -qx < kOpposite) return true;  // left wall, normal (-1, 0) from i
    if (half - a.r - a.x <= tol && qx < kOpposite) return true;
    if (scene.height - a.r - a.y <= tol && qy < kOpposite) return true;
    if (a.y - a.r <= tol && floor_closed() && -qy < kOpposite) return true;
  }
  bool found = false;
  for_neighbours(i, [&](std::uint32_t k) {
    if (found || k == j || gravity_factor[k] != 0.0) return;
    const Grain& b = grains[k];
    double dx = b.x - a.x, dy = b.y - a.y;
    wrap(dx, dy);
    const double dist = std::sqrt(dx * dx + dy * dy);
    found = dist - (a.r + b.r) <= kWedgeGap * (a.r + b.r) && (dx * qx + dy * qy) < kOpposite * dist;
  });
  return found;
}

// Awake grain i meets resting grain j at T, with normal approach speed s.
// From rest.v_wake on, j (and what it supports) wakes and the two collide as
// a pair. Slower, i bounces off j as off an immovable disk: its normal speed
// leaves as e s, e = mu (the scene's), 1 where the collapse model says so (as
// for a pair) or below rest.v_elastic, and at least rest.v_min; j does not move.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::hit_resting(std::uint32_t i, std::uint32_t j, double T, RunResult& res) {
  Grain& a = grains[i];
  const Grain& b = grains[j];
  advance(a, T);
  double dx = b.x - a.x, dy = b.y - a.y;
  wrap(dx, dy);
  const double dist = std::sqrt(dx * dx + dy * dy);
  const double qx = dx / dist, qy = dy / dist;
  const double s = std::max(a.vx * qx + a.vy * qy, 0.0);  // approach speed (0: pressed in at rest)
  if (s >= scene.rest_v_wake) {
    wake(j, T);
    return collide(i, j, T, res);
  }
  if (wedged(i, j, qx, qy)) return hit_wedge(i, j, T, qx, qy, s, dist, res);
  double mu = scene.mu;
  bool by_model = false;
  if (scene.collapse_model == CollapseModel::kTC) {
    by_model = T - t_last[i] < scene.tc;
  } else if (scene.collapse_model == CollapseModel::kThreshold) {
    by_model = s < scene.v_threshold;
  }
  const double loss_at_mu = 0.5 * (1.0 - scene.mu * scene.mu) * scene.mass * s * s;
  if (by_model && scene.mu != 1.0) {
    mu = 1.0;
    ++counters.elastic_by_model;
    detail::neumaier_add(counters.energy_kept_by_model, kept_comp, loss_at_mu);
  } else if (s < scene.rest_v_elastic && scene.mu != 1.0) {
    mu = 1.0;
    ++counters.rest_elastic;
    counters.energy_kept_by_rest += loss_at_mu;
  }
  const double out = rebound_speed(mu * s);
  const Vec2 v1b{a.vx, a.vy};
  a.vx -= (s + out) * qx;
  a.vy -= (s + out) * qy;
  ++a.ncoll;
  const double lost = 0.5 * scene.mass * (s * s - (mu * s) * (mu * s));  // the kick's gain is counted apart
  detail::neumaier_add(counters.energy_dissipated, dissipated_comp, lost);
  ++counters.collisions;
  ++counters.rest_bounces;
  emit_obstacle_hit(i, j, T, v1b, {qx, qy}, dist, s > 0.0 ? out / s : 1.0, lost);
  const bool ci = note_collision(i, T);
  predict_all(i);
  try_sleep(i, T, true);
  if (ci) {
    collapse_report(res, i, j, T);
    return false;
  }
  return true;
}

// The record of grain i falling asleep (its velocity, at T, not yet set to
// 0) or waking at T.
template <bool G, bool P, bool S>
void Impl<G, P, S>::emit_rest(std::uint32_t i, double T, bool asleep) {
  if (!observers.wants_rest()) return;
  const Grain& a = grains[i];
  RestChange rec;
  rec.time = t_offset + T;
  rec.id = grain_id[i];
  rec.r = {a.x, a.y};
  rec.v_before = {a.vx, a.vy};
  rec.asleep = asleep;
  observers.rest(rec);
}

// The pair record of awake grain i's hit (at T) on resting grain j, whose
// velocity stays 0: v1b before, i's velocity now after.
template <bool G, bool P, bool S>
void Impl<G, P, S>::emit_obstacle_hit(std::uint32_t i, std::uint32_t j, double T, Vec2 v1b, Vec2 q, double dist,
                                      double restitution, double lost) {
  if (!observers.wants_pair()) return;
  const Grain& a = grains[i];
  PairCollision rec;
  rec.time = t_offset + T;
  rec.i = grain_id[i];
  rec.j = grain_id[j];
  rec.r1 = {a.x, a.y};
  rec.r2 = {grains[j].x, grains[j].y};
  rec.v1_before = v1b;
  rec.v2_before = {0.0, 0.0};
  rec.v1_after = {a.vx, a.vy};
  rec.v2_after = {0.0, 0.0};
  rec.q = q;
  rec.distance = dist;
  rec.restitution = restitution;
  rec.energy_lost = lost;
  observers.pair(rec);
}

// Awake grain i (at T) wedged between resting grain j and a fixed obstacle
// opposite it (wedged()): it cannot move along q, so its normal velocity is
// removed (restitution 0, the loss m s^2 / 2 counted as dissipated) instead
// of reflected, and it falls asleep at once when static supports hold it
// (its remaining kinetic energy counted as removed by sleeping); otherwise it
// moves on across the slot's line.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::hit_wedge(std::uint32_t i, std::uint32_t j, double T, double qx, double qy, double s, double dist,
                              RunResult& res) {
  Grain& a = grains[i];
  const Vec2 v1b{a.vx, a.vy};
  a.vx -= s * qx;
  a.vy -= s * qy;
  ++a.ncoll;
  const double lost = 0.5 * scene.mass * s * s;
  detail::neumaier_add(counters.energy_dissipated, dissipated_comp, lost);
  ++counters.collisions;
  ++counters.rest_bounces;
  emit_obstacle_hit(i, j, T, v1b, {qx, qy}, dist, 0.0, lost);
  // Counted by the collapse detector like any bounce: a run of wedge stops at
  // one instant ends as `collapse` instead of looping.
  if (note_collision(i, T)) {
    collapse_report(res, i, j, T);
    return false;
  }
  if (supported(i, [](std::uint32_t) { return false; })) {
    fall_asleep(i, T);
    return true;
  }
  predict_all(i);
  return true;
}

// After a pair collision of awake grains i and j: each may fall asleep, the
// lower first (it may become the other's support).
template <bool G, bool P, bool S>
void Impl<G, P, S>::rest_after_pair(std::uint32_t i, std::uint32_t j, double T) {
  const Grain& a = grains[i];
  const Grain& b = grains[j];
  const bool i_lower = a.x * gx() + a.y * gy() >= b.x * gx() + b.y * gy();
  try_sleep(i_lower ? i : j, T);
  try_sleep(i_lower ? j : i, T);
}

// The run's stop when no event is left and every grain rests.
template <bool G, bool P, bool S>
bool Impl<G, P, S>::stop_at_rest(const RunLimits& limits, double t_stop, RunResult& res) const {
  if (!scene.rest || sleeping != grains.size() || !(limits.until_rest || t_stop == kInf)) return false;
  res.reason = StopReason::kAtRest;
  std::ostringstream os;
  os << "every grain rests at t = " << abs_time() << " (" << counters.rest_sleeps << " sleeps, " << counters.rest_wakes
     << " wakes so far)";
  res.message = os.str();
  return true;
}
