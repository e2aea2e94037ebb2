#!/usr/bin/python3
"""granular report: the figures and the table of Denniston & Li (1999) from a results file.

Run by `granular report` (tools/granular/cmd_report.cpp), which checks the
inputs, runs `granular fit` and passes its JSON here; it can also be run by
hand with Debian's /usr/bin/python3 (python3-matplotlib, python3-h5py,
python3-numpy):

    /usr/bin/python3 report.py --results W50.h5 --out DIR [--compare W100.h5]
        [--checkpoint STATE.h5] [--summary RUN.json] [--fit FIT.json]
        [--reference data/reference/denniston-li-1999.toml]

Writes DIR/*.png (one file per figure panel, docs/reproduce.md lists them),
DIR/table.json (a list of {name, paper, value, error, agrees, ...}),
DIR/figures.json (each figure, whether it has data and what is missing) and
DIR/index.html (the page embedding both). A quantity whose estimator is not
in the results file is still drawn as a figure with a "not measured" note
and its table entry has value null and agrees null. Errors: one line on
stderr, "granular report: FILE: what", exit code 1.
"""

import argparse
import html
import json
import math
import os
import sys
import tomllib

import numpy as np

try:
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
except ImportError as exc:  # pragma: no cover - environment problem
    print(f"granular report: {sys.executable}: cannot import {exc.name} "
          "(install Debian's python3-matplotlib python3-h5py python3-numpy)", file=sys.stderr)
    sys.exit(1)

HEX_CLOSE_PACKING = math.pi / (2.0 * math.sqrt(3.0))  # 0.9069, 2-D hexagonal close packing
WALL_MARGIN = 5.0  # radii: the "bulk" excludes 2.5 mean diameters next to each side wall
INTERVAL_Z = 1.6448536269514722  # 90% two-sided, the fit library's default level

# Units of the scene (docs/physics.md): length in mean grain radii, mass in grain masses,
# time in sqrt(radius/|g|) at |g| = 1.
U_LEN = "radius"
U_VEL = "radius/time"
U_STRESS = "mass/time$^2$"
U_FORCE_DENS = "mass/(radius time$^2$)"


class ReportError(Exception):
    """One line for the user (the tool prefixes "granular report: ")."""


def to_str(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.shape == ():
        return to_str(v[()])
    return v


def finite_or_none(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# --- reading the results file ----------------------------------------------------------

class Results:
    def __init__(self, path):
        self.path = path
        if not os.path.exists(path):
            raise ReportError(f"{path}: no such file")
        try:
            self.f = h5py.File(path, "r")
        except OSError:
            raise ReportError(f"{path}: cannot open as HDF5 (not an HDF5 file, truncated or corrupt)")
        fmt = to_str(self.f.attrs.get("format", ""))
        if fmt != "granular-results":
            what = f"attribute format = {fmt!r}" if fmt else "no attribute format"
            raise ReportError(f"{path}: not a granular results file ({what}; "
                              "granular run --estimators ... --out FILE writes one)")
        self.scene = {k: to_str(v) for k, v in self.f["scene"].attrs.items()} if "scene" in self.f else {}
        self.run = {k: to_str(v) for k, v in self.f["run"].attrs.items()} if "run" in self.f else {}
        self.estimators = sorted(self.f["estimators"].keys()) if "estimators" in self.f else []

    def has(self, est, name=None):
        g = f"estimators/{est}/results"
        if g not in self.f:
            return False
        return name is None or name in self.f[g]

    def arr(self, est, name):
        """(value, error) as float arrays; error is NaN where the file has none."""
        if not self.has(est, name):
            return None, None
        r = self.f[f"estimators/{est}/results"]
        v = np.asarray(r[name][()], dtype=float)
        e = np.asarray(r[name + "_err"][()], dtype=float) if name + "_err" in r else np.full_like(v, np.nan)
        return v, e

    def option(self, est, key):
        g = f"estimators/{est}"
        if g not in self.f:
            return None
        try:
            return json.loads(to_str(self.f[g].attrs.get("options", "{}"))).get(key)
        except json.JSONDecodeError:
            return None

    def width(self):
        return float(self.scene.get("width", np.nan))

    def grains(self):
        return finite_or_none(self.scene.get("grains"))

    def slice_index(self, est, height):
        """Index of the slice nearest `height`, or None (with the reason)."""
        y, _ = self.arr(est, "slice_y")
        if y is None or y.size == 0:
            return None, f"no slices in {est}: run with --set slices={height:g}"
        i = int(np.argmin(np.abs(y - height)))
        if abs(y[i] - height) > 2.0:
            return None, f"{est} has slices at y = {', '.join(f'{v:g}' for v in y)}: run with --set slices={height:g}"
        return i, None


# --- figures -------------------------------------------------------------------------

class Figures:
    def __init__(self, out):
        self.out = out
        self.items = []

    def new(self, size=(5.0, 3.6)):
        fig, ax = plt.subplots(figsize=size, dpi=110)
        return fig, ax

    def save(self, fig, name, title, caption, missing):
        path = os.path.join(self.out, name)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        self.items.append({"file": name, "title": title, "caption": caption,
                           "measured": not missing, "missing": missing})


def note_missing(ax, missing):
    ax.text(0.5, 0.5, "not measured:\n" + "\n".join(missing), transform=ax.transAxes, ha="center",
            va="center", color="firebrick", fontsize=9, wrap=True,
            bbox=dict(boxstyle="round", fc="white", ec="firebrick"))


def band(ax, x, y, e, label, style="-", color=None, marker=None):
    line, = ax.plot(x, y, style, color=color, marker=marker, ms=3, label=label)
    if e is not None and np.any(np.isfinite(e)):
        ax.fill_between(x, y - e, y + e, color=line.get_color(), alpha=0.25, lw=0)
    return line


def need(res, est, names, extra=""):
    """Missing-data notes for estimator `est` and its arrays `names`."""
    if res is None:
        return [f"no results file{extra}"]
    if not res.has(est):
        return [f"{res.path} has no '{est}': run with --estimators ...,{est}{extra}"]
    return [f"{res.path}: {est} has no '{n}'" for n in names if not res.has(est, n)]


def slice_arrays(res, est, names, height, missing):
    """The slice of each array at `height` (or None, with notes added to `missing`)."""
    m = need(res, est, names + ["slice_y"])
    if m:
        missing += m
        return None
    i, why = res.slice_index(est, height)
    if i is None:
        missing.append(why)
        return None
    out = {"x": res.arr(est, "x")[0]}
    for n in names:
        v, e = res.arr(est, n)
        out[n] = (v[i], e[i])
    return out


def fig_snapshot(figs, res, checkpoint):
    missing = []
    W = res.width()
    H = float(res.scene.get("height", 300.0))
    fig, ax = figs.new(size=(3.2, 7.5))
    if checkpoint is None:
        missing.append("no checkpoint: pass --checkpoint STATE.h5 (granular run --checkpoint STATE.h5)")
    else:
        try:
            with h5py.File(checkpoint, "r") as c:
                e = c["engine"]
                t_now = float(e.attrs["t_now"])
                dt = t_now - e["t"][()]  # grains are stored at their local times
                gx = float(c["scene"].attrs.get("gravity_x", 0.0)) if "scene" in c else 0.0
                gy = float(c["scene"].attrs.get("gravity_y", -1.0)) if "scene" in c else -1.0
                x = e["x"][()] + e["vx"][()] * dt + 0.5 * gx * dt**2
                y = e["y"][()] + e["vy"][()] * dt + 0.5 * gy * dt**2
                vy = e["vy"][()] + gy * dt
                r = e["radius"][()]
                t_abs = t_now + float(e.attrs["t_offset"])
        except (OSError, KeyError) as exc:
            raise ReportError(f"{checkpoint}: not a granular checkpoint ({exc})")
        speed = -vy  # downward speed: yellow fast, blue slow (viridis), as the paper's Fig. 1a
        lim = np.nanpercentile(speed, [2, 98])
        coll = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=np.c_[x, y],
                                 offset_transform=ax.transData, cmap="viridis", edgecolors="none")
        coll.set_array(speed)
        coll.set_clim(*lim)
        ax.add_collection(coll)
        cb = fig.colorbar(coll, ax=ax, fraction=0.08, pad=0.02)
        cb.set_label(f"$-v_y$ [{U_VEL}]")
        ax.set_title(f"{len(r)} grains, t = {t_abs:.1f}", fontsize=9)
    ax.plot([-W / 2, -W / 2], [0, H], "k-", lw=1)
    ax.plot([W / 2, W / 2], [0, H], "k-", lw=1)
    ax.plot([-W / 2, W / 2], [0, 0], "k:", lw=1)
    ax.set_xlim(-W / 2 - 2, W / 2 + 2)
    ax.set_ylim(-2, H + 2)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(f"y [{U_LEN}]")
    if missing:
        note_missing(ax, missing)
    figs.save(fig, "fig1a_snapshot.png", "Fig. 1a: snapshot",
              "Grains as disks of their true size, coloured by the downward speed -v_y "
              "(yellow fast, blue slow); side walls solid, sieve dotted.", missing)


def fig_profiles(figs, res, height):
    specs = [
        ("fig1b_velocity.png", "Fig. 1b: mean vertical velocity", [("slice_velocity", 1, r"$\langle v_y\rangle$", "-")],
         rf"$\langle v_y\rangle$ [{U_VEL}]"),
        ("fig1c_fluctuations.png", "Fig. 1c: velocity fluctuations",
         [("slice_velocity_fluctuation", 0, r"$\delta v_x$", "-"), ("slice_velocity_fluctuation", 1, r"$\delta v_y$", "--")],
         rf"rms fluctuation [{U_VEL}]"),
        ("fig1d_density.png", "Fig. 1d: density", [("slice_density", None, r"$\rho$", "-")], rf"$\rho$ [mass/{U_LEN}$^2$]"),
    ]
    for name, title, curves, ylabel in specs:
        missing = []
        s = slice_arrays(res, "profiles", sorted({c[0] for c in curves}), height, missing)
        fig, ax = figs.new()
        if s is not None:
            for arr, comp, label, style in curves:
                v, e = s[arr]
                if comp is not None:
                    v, e = v[..., comp], e[..., comp]
                band(ax, s["x"], v, e, label, style)
            ax.legend(fontsize=8)
        else:
            note_missing(ax, missing)
        ax.set_xlabel(f"x [{U_LEN}]")
        ax.set_ylabel(ylabel)
        ax.set_title(f"across the chute at y = {height:g}", fontsize=9)
        figs.save(fig, name, title, f"Profiles across the chute at y = {height:g}, bands: ±1 standard error "
                  "(block averaging over time windows).", missing)


def fig_correlation(figs, res, compare):
    missing = []
    fig, ax = figs.new()
    drawn = 0
    for r, marker in ((res, "^"), (compare, "s")):
        if r is None:
            missing.append("no W = 100 results: pass --compare W100.h5")
            continue
        m = need(r, "correlation", ["xi", "cvx_norm"])
        if m:
            missing += m
            continue
        xi = r.arr("correlation", "xi")[0]
        c, e = r.arr("correlation", "cvx_norm")
        ax.errorbar(xi, c, yerr=np.where(np.isfinite(e), e, 0), fmt=marker, ms=4, capsize=2, lw=0.8,
                    label=f"W = {r.width():g}")
        drawn += 1
    if drawn:
        ax.axhline(0, color="gray", lw=0.5)
        ax.legend(fontsize=8)
    if missing:
        note_missing(ax, missing)
    ax.set_xlabel(r"$(x - x_0)/W$")
    ax.set_ylabel(r"$\langle \delta v_x(x_0)\,\delta v_x(x)\rangle$ / $\langle \delta v_x(x_0)^2\rangle$")
    figs.save(fig, "fig2a_correlation.png", "Fig. 2a: velocity correlation",
              "Correlation of v_x with its value at x0 (the estimator's origin; the paper: (0, 133)), "
              "against (x - x0)/W, W = 50 (triangles) and W = 100 (squares); error bars ±1 s.e.", missing)


def fig_power_law(figs, res, fit, kind):
    """Fig. 2b: the paper's N(tau) is the (unnormalised) histogram of free times, i.e. the density
    `{kind}_density`, and its alpha = 2.75 the density exponent (docs/fits.md, "The exponent
    convention"). Left: the density, log-log, with the fitted tau^-alpha (alpha = fit.json `alpha`,
    the density exponent) over the fitted window [x_min, inf), normalised to the data: the model
    density S(x_min) (alpha - 1)/x_min (x/x_min)^-alpha, S(x_min) the measured fraction of flights
    at or above x_min. Right: the survival function S = P(T > tau), with (x/x_min)^-(alpha - 1)."""
    if kind == "tau":
        name, title, xlabel = "fig2b_free_times.png", "Fig. 2b: free-time distribution N(τ)", "τ [time]"
        ylabel, alpha_key, sym = r"$N(\tau)$: density of free times [1/time]", "alpha", r"\tau"
        what = "free times"
    else:
        name, title, xlabel = "fig2b_free_paths.png", "Fig. 2b': free-path distribution", f"l [{U_LEN}]"
        ylabel, alpha_key, sym = f"density of free paths [1/{U_LEN}]", "path_alpha", "l"
        what = "free paths (arc length)"
    missing = need(res, "free-times", [f"{kind}_edges", f"{kind}_density"])
    fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(9.0, 3.6), dpi=110)
    if not missing:
        x = res.arr("free-times", f"{kind}_edges")[0]
        d, de = res.arr("free-times", f"{kind}_density")
        de = de if de is not None else np.full_like(d, np.nan)
        centres = np.sqrt(x[:-1] * x[1:])
        ok = (centres > 0) & np.isfinite(d) & (d > 0)
        ax.errorbar(centres[ok], d[ok], yerr=np.where(np.isfinite(de[ok]), de[ok], 0), fmt="o", ms=3, lw=0.8,
                    label="measured (±1 s.e.)")
        have_s = res.has("free-times", f"{kind}_survival")
        if have_s:
            sv, se = res.arr("free-times", f"{kind}_survival")
            se = se if se is not None else np.full_like(sv, np.nan)
            oks = (x > 0) & np.isfinite(sv) & (sv > 0)
        a = fit.get(alpha_key)
        xmin = fit.get(alpha_key + "_xmin")
        if a is not None and xmin is not None and a > 1 and xmin > 0 and np.any(ok):
            # The fraction of flights at or above x_min (log-interpolated survival), else matched at x_min.
            s0 = None
            if have_s and np.sum(oks) >= 2 and x[oks].min() <= xmin <= x[oks].max():
                s0 = float(np.exp(np.interp(np.log(xmin), np.log(x[oks]), np.log(sv[oks]))))
            # Up to the upper edge of the last non-empty bin (the data's reach).
            hi = max(float(x[1:][ok].max()), xmin * 1.01)
            xs = np.geomspace(xmin, hi, 50)
            if s0 is not None:
                amp = lambda al: s0 * (al - 1.0) / xmin
            else:
                d0 = float(np.exp(np.interp(np.log(xmin), np.log(centres[ok]), np.log(d[ok]))))
                amp = lambda al: d0
            ax.plot(xs, amp(a) * (xs / xmin) ** (-a), "r-", zorder=3,
                    label=rf"fit $\propto {sym}^{{-\alpha}}$, $\alpha$ = {a:.2f} (${sym} \geq$ {xmin:.3g})")
            ax.plot(xs, amp(2.75) * (xs / xmin) ** (-2.75), "k--", lw=0.8, zorder=3, label=r"paper $\alpha$ = 2.75")
            if have_s and s0 is not None:
                ax_s.plot(xs, s0 * (xs / xmin) ** (-(a - 1.0)), "r-", zorder=3,
                          label=rf"$\propto {sym}^{{-(\alpha-1)}}$ = ${sym}^{{-{a - 1.0:.2f}}}$")
        if np.any(ok):
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize=7)
        else:
            missing.append(f"free-times: no positive {kind} density yet (run longer)")
        if have_s and np.any(oks):
            ax_s.errorbar(x[oks], sv[oks], yerr=np.where(np.isfinite(se[oks]), se[oks], 0), fmt="o", ms=2.5,
                          lw=0.8, color="gray", label="measured")
            ax_s.set_xscale("log")
            ax_s.set_yscale("log")
            ax_s.legend(fontsize=7)
        else:
            ax_s.text(0.5, 0.5, "no survival function", transform=ax_s.transAxes, ha="center", va="center",
                      color="gray", fontsize=9)
    if missing:
        note_missing(ax, missing)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title("density (the paper's N, exponent α)", fontsize=9)
    ax_s.set_xlabel(xlabel)
    ax_s.set_ylabel(r"survival $P(T > \tau)$" if kind == "tau" else "survival P(L > l)")
    ax_s.set_title("survival function (exponent α − 1)", fontsize=9)
    figs.save(fig, name, title, f"Left: the distribution (density, ±1 s.e.) of the {what} between a grain's "
              "collisions near the centre of the column, log-log: the paper's N(τ) up to normalisation, with the "
              "power law τ^-α fitted above x_min (α the density exponent; "
              f"{fit.get(alpha_key + '_source', fit.get('source', ''))}) and the paper's α = 2.75, both normalised "
              "to the fraction of flights above x_min. Right: the survival function P(T > τ), whose exponent is "
              "α − 1.", missing)


def fig_diffusion(figs, res):
    missing = need(res, "diffusion", ["lag", "mean_abs_dx"])
    fig, ax = figs.new()
    if not missing:
        t = res.arr("diffusion", "lag")[0]
        ok = t > 0
        # Lags that few tracers reach (the longest lives in the column) are
        # averages over a handful of grains: shown only while a tenth of the
        # tracers measured at the first lag are still there.
        if res.has("diffusion", "tracers"):
            n_t = np.asarray(res.arr("diffusion", "tracers")[0], dtype=float)
            if n_t.size == t.size and n_t.size > 1 and n_t[1] > 0:
                ok = ok & (n_t >= 0.1 * n_t[1])
        for n, style, label in (("mean_abs_dx", "-", r"$\langle|x(t)-x(0)|\rangle$ single grain"),
                                # The paper: "distance between two particles which started out as
                                # nearest neighbors" -- the centre distance, not its x part.
                                ("pair_distance", "--", r"$|r_i - r_j|$ of grains that started as nearest neighbours"),
                                ("sqrt_reference", "-.", r"$\propto t^{1/2}$")):
            if res.has("diffusion", n):
                v, e = res.arr("diffusion", n)
                good = ok & (v > 0)
                if good.any():
                    band(ax, t[good], v[good], e[good], label, style)
        if ax.lines:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize=8)
        else:
            missing.append("diffusion: no positive distance at any lag yet (run longer)")
            note_missing(ax, missing)
    else:
        note_missing(ax, missing)
    ax.set_xlabel("t [time]")
    ax.set_ylabel(f"distance [{U_LEN}]")
    figs.save(fig, "fig2c_diffusion.png", "Fig. 2c: tracer motion",
              "Mean |x(t) - x(0)| of grains starting near the estimator's origin (the paper: (0, 180)), the centre "
              "distance of pairs that started as nearest neighbours, and t^(1/2); bands ±1 s.e.; lags reached by fewer "
              "than a tenth of the tracers are not drawn.", missing)


def fig_stress(figs, res, height):
    # 3a: sigma_yy
    missing = []
    s = slice_arrays(res, "stress", ["slice_sigma"], height, missing)
    fig, ax = figs.new()
    if s is not None:
        v, e = s["slice_sigma"]
        band(ax, s["x"], v[:, 2], e[:, 2], r"$\sigma_{yy}$")
        ax.legend(fontsize=8)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(rf"$\sigma_{{yy}}$ [{U_STRESS}]")
    ax.set_title(f"y = {height:g}", fontsize=9)
    figs.save(fig, "fig3a_sigma_yy.png", "Fig. 3a: σ_yy", "Stress (kinetic + collisional; compression "
              "negative) across the chute; band ±1 s.e.", missing)

    # 3b: sigma_xy with <q_x q_y> on a second axis
    missing = []
    s = slice_arrays(res, "stress", ["slice_sigma"], height, missing)
    q = slice_arrays(res, "fabric", ["slice_q_q"], height, missing)
    fig, ax = figs.new()
    handles = []
    if s is not None:
        v, e = s["slice_sigma"]
        handles.append(band(ax, s["x"], v[:, 1], e[:, 1], r"$\sigma_{yx}$ (left)"))
    if q is not None:
        ax2 = ax.twinx()
        v, e = q["slice_q_q"]
        handles.append(band(ax2, q["x"], v[:, 1], e[:, 1], r"$\langle q_x q_y\rangle$ (right)", "--", color="tab:red"))
        ax2.set_ylabel(r"$\langle q_x q_y\rangle$")
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper center")
    if missing:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(rf"$\sigma_{{yx}}$ [{U_STRESS}]")
    ax.set_title(f"y = {height:g}", fontsize=9)
    figs.save(fig, "fig3b_sigma_xy.png", "Fig. 3b: σ_yx and the collision bias", "Shear stress (left axis) and "
              "<q_x q_y> over collisions (right axis, dashed); bands ±1 s.e.", missing)

    # 3c: rho g against the stress divergence
    missing = []
    s = slice_arrays(res, "stress", ["slice_dx_sigma_xy", "slice_dy_sigma_yy", "slice_rho_g"], height, missing)
    fig, ax = figs.new()
    if s is not None:
        rg, rge = s["slice_rho_g"]
        a, ae = s["slice_dx_sigma_xy"]
        b, be = s["slice_dy_sigma_yy"]
        band(ax, s["x"], -rg, rge, r"$-\rho g_y$")
        band(ax, s["x"], a + b, np.hypot(ae, be), r"$\partial_x\sigma_{xy}+\partial_y\sigma_{yy}$", ":")
        band(ax, s["x"], b, be, r"$\partial_y\sigma_{yy}$ alone", "-.")
        ax.legend(fontsize=8)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(f"force density [{U_FORCE_DENS}]")
    ax.set_title(f"y = {height:g}", fontsize=9)
    figs.save(fig, "fig3c_balance.png", "Fig. 3c: momentum balance", "The weight per area -ρ g_y and the "
              "stress divergence that carries it (Eq. 4 in the steady state: they are equal); "
              "the band of the sum adds the two errors in quadrature. In the columns next to the walls the "
              "walls' impulses carry the rest of the weight (the stress estimator's exact per-cell `balance` "
              "includes them; the central differences drawn here do not).", missing)


def fig_heat(figs, res, height, fit):
    missing = []
    s = slice_arrays(res, "energy", ["slice_heat_flux_collisional", "slice_fourier_paper"], height, missing)
    fig, ax = figs.new()
    if s is not None:
        v, e = s["slice_heat_flux_collisional"]
        band(ax, s["x"], v[:, 0], e[:, 0], r"$Q_x$")
        v, e = s["slice_fourier_paper"]
        band(ax, s["x"], v[:, 0], e[:, 0], r"$-\rho f_c\,\partial_x T$ (paper's $-\rho f_c \frac{1}{2}\partial_x\langle v^2\rangle$)", ":")
        k = fit.get("kappa_over_rho_fc")
        if k is not None:
            ax.plot([], [], " ", label=rf"fitted $\kappa/\rho f_c$ = {k:.2f}")
        ax.axhline(0, color="gray", lw=0.5)
        ax.legend(fontsize=7)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel("heat flux [mass radius/time$^3$]")
    ax.set_title(f"y = {height:g}", fontsize=9)
    figs.save(fig, "fig3d_heat_flux.png", "Fig. 3d: heat flux", "Q_x = F_x + (σ·v)_x against the paper's "
              "Fourier law with κ = ρ f_c (f_c per grain: ρν, docs/estimators.md); bands ±1 s.e.", missing)


# --- fits ----------------------------------------------------------------------------

def scalar_fit(d, key):
    """A fit JSON entry: a number, or an object with value/low/high/sigma."""
    v = d.get(key)
    if isinstance(v, dict):
        return finite_or_none(v.get("value")), finite_or_none(v.get("low")), finite_or_none(v.get("high")), \
            finite_or_none(v.get("sigma"))
    lo, hi = d.get(key + "_low"), d.get(key + "_high")
    sg = d.get(key + "_sigma", d.get(key + "_err"))
    return finite_or_none(v), finite_or_none(lo), finite_or_none(hi), finite_or_none(sg)


def load_fit(path, res, height, fit_error):
    """The numbers the figures and table share: alpha, path_alpha, kappa/(rho f_c) with intervals."""
    fit = {"source": "granular fit"}
    raw = {}
    if path:
        try:
            with open(path) as fh:
                raw = json.load(fh)
        except (OSError, json.JSONDecodeError) as exc:
            raise ReportError(f"{path}: cannot read the fit JSON ({exc})")
        if not isinstance(raw, dict):
            raise ReportError(f"{path}: the fit JSON is not an object")
    for key in ("alpha", "path_alpha", "kappa_over_rho_fc"):
        v, lo, hi, sg = scalar_fit(raw, key)
        if key == "kappa_over_rho_fc" and v is not None and (lo is None or hi is None):
            k, klo, khi, _ = scalar_fit(raw, "kappa")
            if k and klo is not None and khi is not None:
                lo, hi = v * klo / k, v * khi / k
        if sg is None and lo is not None and hi is not None:
            sg = (hi - lo) / (2 * INTERVAL_Z)
        if v is not None:
            fit[key], fit[key + "_low"], fit[key + "_high"], fit[key + "_sigma"] = v, lo, hi, sg
            fit[key + "_source"] = f"granular fit ({os.path.basename(path)})"
    for key in ("alpha_xmin", "path_alpha_xmin", "alpha_p_value"):
        if finite_or_none(raw.get(key)) is not None:
            fit[key] = float(raw[key])
    why = f"granular fit gave no value ({fit_error})" if fit_error else "granular fit gave no value"
    # Fallbacks computed here, labelled as such, when granular fit did not give the number.
    for key, kind in (("alpha", "tau"), ("path_alpha", "path")):
        if key not in fit:
            r = fallback_alpha(res, kind)
            if r is not None:
                fit[key], fit[key + "_sigma"], fit[key + "_xmin"] = r
                fit[key + "_low"] = fit[key] - INTERVAL_Z * fit[key + "_sigma"]
                fit[key + "_high"] = fit[key] + INTERVAL_Z * fit[key + "_sigma"]
                fit[key + "_source"] = f"report's fallback: binned ML above the KS-chosen x_min; {why}"
    if "kappa_over_rho_fc" not in fit:
        r = fallback_kappa(res, height)
        if r is not None:
            fit["kappa_over_rho_fc"], fit["kappa_over_rho_fc_sigma"] = r
            fit["kappa_over_rho_fc_low"] = r[0] - INTERVAL_Z * r[1]
            fit["kappa_over_rho_fc_high"] = r[0] + INTERVAL_Z * r[1]
            fit["kappa_over_rho_fc_source"] = (f"report's fallback: least squares of Q_x on -rho f_c d_x T "
                                               f"across the slice y = {height:g} (bulk); {why}")
    if fit.get("alpha_source", "").startswith("report"):
        fit["source"] = "report's fallback fit"
    return fit


def fallback_alpha(res, kind):
    """Density exponent alpha (the paper's, as fit.json `alpha`) from the binned survival: ML of a
    continuous power law with the samples at their bins' geometric centres (Clauset, Shalizi &
    Newman 2009, Sec. 3.1), alpha = 1 + n / sum ln(x / x_min), x_min the bin edge minimising the
    KS distance between the tail's conditional survival and the fitted (x/x_min)^-(alpha - 1)
    (their Sec. 3.3), tails of at least 50 flights. Error (alpha - 1)/sqrt(n_tail) at fixed x_min.
    Returns (alpha, sigma, x_min)."""
    if not res.has("free-times", f"{kind}_survival") or not res.has("free-times", f"{kind}_edges"):
        return None
    x = res.arr("free-times", f"{kind}_edges")[0]
    s = res.arr("free-times", f"{kind}_survival")[0]
    n_total = finite_or_none(res.arr("free-times", "flights")[0]) if res.has("free-times", "flights") else None
    if n_total is None or x.size < 3 or s.size != x.size or s[0] <= 0:
        return None
    counts_all = n_total * (s[:-1] - s[1:])
    centres_all = np.sqrt(x[:-1] * x[1:])
    best = None
    for i in range(x.size - 3):
        n = counts_all[i:].sum()
        if n < 50 or x[i] <= 0:
            break
        m = np.sum(counts_all[i:] * np.log(centres_all[i:] / x[i])) / n
        if m <= 0:
            continue
        a_s = 1.0 / m                     # survival exponent alpha - 1
        cond = s[i:] / s[i]
        ks = np.max(np.abs(cond - (x[i:] / x[i]) ** (-a_s)))
        if best is None or ks < best[0]:
            best = (ks, 1.0 + a_s, a_s / math.sqrt(n), float(x[i]))
    return None if best is None else best[1:]


def fallback_kappa(res, height):
    """k minimising sum ((Q - k F)/sigma_Q)^2 over the bulk cells of the slice, F = -rho f_c d_x T."""
    miss = []
    s = slice_arrays(res, "energy", ["slice_heat_flux_collisional", "slice_fourier_paper"], height, miss)
    if s is None:
        return None
    q, qe = s["slice_heat_flux_collisional"]
    f, _ = s["slice_fourier_paper"]
    q, qe, f = q[:, 0], qe[:, 0], f[:, 0]
    bulk = np.abs(s["x"]) < res.width() / 2 - WALL_MARGIN
    ok = bulk & np.isfinite(q) & np.isfinite(f) & np.isfinite(qe) & (qe > 0)
    if ok.sum() < 3:
        return None
    w = 1.0 / qe[ok] ** 2
    sff = np.sum(w * f[ok] ** 2)
    if sff <= 0:
        return None
    return float(np.sum(w * q[ok] * f[ok]) / sff), float(1.0 / math.sqrt(sff))


# --- the table -------------------------------------------------------------------------

def agrees(ref, value, error, low, high):
    """The reference entry's rule (its `rule` field, docs/validation.md)."""
    rule = ref.get("rule")
    p = ref.get("value")
    if value is None or rule is None or rule == "none":
        return None
    if rule == "sigma":
        if error is None:
            return None
        comb = math.hypot(error, float(ref.get("error", 0.0)))
        return abs(value - p) < float(ref.get("sigmas", 2.0)) * comb
    if rule == "interval":
        if low is None or high is None:
            return None
        return low <= p <= high
    if rule == "abs":
        return abs(value - p) <= float(ref["tolerance"])
    if rule == "factor":
        f = float(ref["factor"])
        if value <= 0 or p <= 0:
            return False
        return p / f <= value <= p * f
    if rule == "greater":
        return value > float(ref["threshold"])
    raise ReportError(f"reference entry rule = {rule!r}: not one of sigma, interval, abs, factor, greater, none")


def slice_bulk_mean(res, est, name, height, comp=None):
    """Mean over the bulk cells (|x| < W/2 - 5) of a slice, with its error. The estimators compute
    `slice_bulk_<name>` themselves (the same columns), whose block-averaged error accounts for the
    correlation between neighbouring cells; files without it fall back to the mean of the cells'
    errors (the fully correlated, conservative bound)."""
    bulk_name = name.replace("slice_", "slice_bulk_", 1)
    if comp is None and res.has(est, bulk_name):
        i, why = res.slice_index(est, height)
        if i is None:
            return None, None, why
        v, e = res.arr(est, bulk_name)
        if np.isfinite(v[i]):
            return float(v[i]), finite_or_none(e[i]), None
    miss = []
    s = slice_arrays(res, est, [name], height, miss)
    if s is None:
        return None, None, "; ".join(miss)
    v, e = s[name]
    if comp is not None:
        v, e = v[..., comp], e[..., comp]
    bulk = (np.abs(s["x"]) < res.width() / 2 - WALL_MARGIN) & np.isfinite(v)
    if not bulk.any():
        return None, None, f"{est}.{name}: no finite bulk value at y = {height:g}"
    err = finite_or_none(np.nanmean(e[bulk]))
    return float(np.mean(v[bulk])), err, None


def build_table(res, ref, fit, summary, height):
    rows = []

    def add(key, value, error=None, low=None, high=None, note=None, unit=""):
        r = ref.get(key)
        if r is None:
            raise ReportError(f"reference file: no entry [{key}]")
        value, error = finite_or_none(value), finite_or_none(error)
        rows.append({
            "name": key,
            "description": r.get("description", ""),
            "paper": r.get("value"),
            "paper_error": r.get("error"),
            "value": value,
            "error": error,
            "low": finite_or_none(low),
            "high": finite_or_none(high),
            "unit": unit,
            "agrees": agrees(r, value, error, finite_or_none(low), finite_or_none(high)),
            "rule": r.get("compare", ""),
            "where": r.get("where", ""),
            "note": note or "",
        })

    for key in ("alpha", "path_alpha"):
        if key in fit:
            note = fit[key + "_source"]
            if key == "alpha" and "alpha_p_value" in fit:
                note += f"; goodness-of-fit p = {fit['alpha_p_value']:.2f}"
            add(key, fit[key], fit.get(key + "_sigma"), fit.get(key + "_low"), fit.get(key + "_high"), note)
        else:
            add(key, None, note="not measured: run with --estimators ...,free-times (and granular fit)")

    v, e, why = slice_bulk_mean(res, "profiles", "slice_packing_fraction", height)
    add("packing_fraction_over_close_packing", None if v is None else v / HEX_CLOSE_PACKING,
        None if e is None else e / HEX_CLOSE_PACKING,
        note=why or f"bulk mean of the area fraction at y = {height:g} (|x| < W/2 - {WALL_MARGIN:g}) / 0.9069")

    v, e, why = slice_bulk_mean(res, "stress", "slice_dy_sigma_yy", height)
    rg, _, _ = slice_bulk_mean(res, "stress", "slice_rho_g", height)
    note = why or f"bulk mean at y = {height:g}"
    if v is not None and rg:
        note += f"; rho g_y = {rg:.4f} there, |g| = {math.hypot(float(res.scene.get('gravity_x', 0)), float(res.scene.get('gravity_y', -1))):g}"
    add("dy_sigma_yy", v, e, note=note, unit="mass/(length time^2)")

    f, fe, _ = slice_bulk_mean(res, "stress", "slice_shear_fraction", height)
    a, ae, why = slice_bulk_mean(res, "stress", "slice_dx_sigma_xy", height)
    if f is not None:  # computed, with its error, by the stress estimator
        add("shear_carries_weight", f, fe, note=f"d_x sigma_xy / (-rho g_y), bulk mean at y = {height:g}")
    elif a is not None and rg:
        frac = a / -rg
        add("shear_carries_weight", frac, None if ae is None else ae / abs(rg),
            note=f"d_x sigma_xy / (-rho g_y), bulk mean at y = {height:g}")
    else:
        add("shear_carries_weight", None, note=why or "no rho g")

    if "kappa_over_rho_fc" in fit:
        add("kappa_over_rho_fc", fit["kappa_over_rho_fc"], fit.get("kappa_over_rho_fc_sigma"),
            fit.get("kappa_over_rho_fc_low"), fit.get("kappa_over_rho_fc_high"), fit["kappa_over_rho_fc_source"])
    else:
        add("kappa_over_rho_fc", None, note="not measured: run with --estimators ...,energy --set slices=100")

    if res.has("diffusion", "exit_abs_dx"):
        v, e = res.arr("diffusion", "exit_abs_dx")
        exits = finite_or_none(res.arr("diffusion", "exits")[0]) if res.has("diffusion", "exits") else None
        note = f"<|x(t) - x(0)|> at the tracers' exit from the column ({exits:g} exits)" if exits else \
            "<|x(t) - x(0)|> at the tracers' exit from the column"
        if finite_or_none(v) is None and res.has("diffusion", "mean_abs_dx"):
            # No tracer left the column in this run: the longest lag measured is a lower bound.
            t = res.arr("diffusion", "lag")[0]
            m, me = res.arr("diffusion", "mean_abs_dx")
            ok = np.flatnonzero(np.isfinite(m))
            if ok.size:
                v, e = m[ok[-1]], me[ok[-1]]
                note = (f"no tracer exited the column in this run: <|x(t) - x(0)|> at the longest lag, t = "
                        f"{t[ok[-1]]:.3g}, a lower bound")
        add("lateral_motion_radii", v, e, note=note, unit="radius")
    else:
        add("lateral_motion_radii", None, note="not measured: run with --estimators ...,diffusion")

    tracked = finite_or_none(res.run.get("collisions"))
    discarded = finite_or_none(res.run.get("transient_collisions"))
    grains = res.grains()
    add("collisions_discarded", discarded, note="from the results file's /run")
    add("collisions_tracked", tracked, note="from the results file's /run")
    add("collisions_per_grain", tracked / grains if tracked and grains else None, note="tracked / grains")
    escapes = finite_or_none((summary or {}).get("sieve_escapes"))
    if escapes is not None and grains:
        add("passes_through_system", escapes / grains, note="sieve escapes of the measured part / grains (run summary)")
    else:
        add("passes_through_system", None, note="not measured: pass --summary RUN.json (granular run --summary)")
    return rows


# --- the page ------------------------------------------------------------------------

def fmt(v):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, list):
        return "–".join(fmt(x) for x in v)
    if isinstance(v, (int, float)):
        a = abs(v)
        return f"{v:.3g}" if (a >= 1e4 or (a < 1e-2 and a > 0)) else f"{v:.4g}"
    return str(v)


def write_page(out, res, compare, table, figures, fit):
    e = html.escape
    rows = []
    for r in table:
        ours = fmt(r["value"])
        if r["error"] is not None:
            ours += f" ± {fmt(r['error'])}"
        if r["low"] is not None and r["high"] is not None:
            ours += f" [{fmt(r['low'])}, {fmt(r['high'])}]"
        paper = fmt(r["paper"]) + (f" ± {fmt(r['paper_error'])}" if r.get("paper_error") is not None else "")
        ag = {True: "yes", False: "<b>no</b>", None: "—"}[r["agrees"]]
        rows.append(f"<tr><td>{e(r['name'])}</td><td>{e(r['description'])}</td><td>{e(paper)}</td>"
                    f"<td>{e(ours)}</td><td>{ag}</td><td>{e(r['rule'])}<br><small>{e(r['note'])}</small></td></tr>")
    figs = []
    for f in figures:
        warn = "" if f["measured"] else ("<p class=miss>not measured: " + e("; ".join(f["missing"])) + "</p>")
        figs.append(f"<figure><img src=\"{e(f['file'])}\" alt=\"{e(f['title'])}\"><figcaption><b>{e(f['title'])}.</b> "
                    f"{e(f['caption'])}{warn}</figcaption></figure>")
    run = ", ".join(f"{k} = {v}" for k, v in sorted(res.run.items()))
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>granular report: {e(res.scene.get('name', ''))}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 6px;vertical-align:top;font-size:90%}} figure{{display:inline-block;
width:48%;vertical-align:top;margin:4px}} img{{max-width:100%}} .miss{{color:firebrick}}</style></head><body>
<h1>Denniston &amp; Li (1999), reproduced</h1>
<p>Results: <code>{e(res.path)}</code> (scene “{e(str(res.scene.get('name', '')))}”, W = {res.width():g}){
    '' if compare is None else f"; W = {compare.width():g} for Fig. 2a: <code>{e(compare.path)}</code>"}.<br>
<small>Run: {e(run)}</small></p>
<p>Units: length in mean grain radii, mass in grain masses, time in √(radius/|g|) at |g| = 1 (the scene's units).
Error bars and bands are ±1 standard error from block averaging over time windows; intervals are 90%.</p>
<h2>Numbers</h2>
<table><tr><th>quantity</th><th>what</th><th>paper</th><th>ours</th><th>agrees</th><th>rule / notes</th></tr>
{''.join(rows)}</table>
<p>Also in <a href="table.json">table.json</a>. Fits: {e(fit.get('source', ''))}.</p>
<h2>Figures</h2>
{''.join(figs)}
</body></html>
"""
    with open(os.path.join(out, "index.html"), "w") as fh:
        fh.write(page)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--compare")
    ap.add_argument("--checkpoint")
    ap.add_argument("--summary")
    ap.add_argument("--fit")
    ap.add_argument("--fit-error", default="")
    ap.add_argument("--reference", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                                        "data", "reference", "denniston-li-1999.toml"))
    ap.add_argument("--height", type=float, default=None, help="profile height (default: the reference's)")
    a = ap.parse_args(argv)
    try:
        try:
            with open(a.reference, "rb") as fh:
                ref = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ReportError(f"{a.reference}: cannot read the reference values ({exc})")
        height = a.height if a.height is not None else float(ref.get("points", {}).get("profile_height", 100.0))
        res = Results(a.results)
        compare = Results(a.compare) if a.compare else None
        summary = None
        if a.summary:
            try:
                with open(a.summary) as fh:
                    summary = json.load(fh)
            except (OSError, json.JSONDecodeError) as exc:
                raise ReportError(f"{a.summary}: cannot read the run summary ({exc})")
        if a.checkpoint and not os.path.exists(a.checkpoint):
            raise ReportError(f"{a.checkpoint}: no such file")
        os.makedirs(a.out, exist_ok=True)
        fit = load_fit(a.fit, res, height, a.fit_error)
        figs = Figures(a.out)
        fig_snapshot(figs, res, a.checkpoint)
        fig_profiles(figs, res, height)
        fig_correlation(figs, res, compare)
        fig_power_law(figs, res, fit, "tau")
        fig_power_law(figs, res, fit, "path")
        fig_diffusion(figs, res)
        fig_stress(figs, res, height)
        fig_heat(figs, res, height, fit)
        table = build_table(res, ref, fit, summary, height)
        with open(os.path.join(a.out, "table.json"), "w") as fh:
            json.dump(table, fh, indent=1, allow_nan=False)
        with open(os.path.join(a.out, "figures.json"), "w") as fh:
            json.dump(figs.items, fh, indent=1)
        write_page(a.out, res, compare, table, figs.items, fit)
    except ReportError as exc:
        print(f"granular report: {exc}", file=sys.stderr)
        return 1
    n_missing = sum(1 for f in figs.items if not f["measured"])
    print(f"report: {len(figs.items)} figures ({n_missing} with missing data), {len(table)} table entries "
          f"({sum(1 for r in table if r['agrees'])} agree) in {a.out}/index.html")
    return 0


if __name__ == "__main__":
    sys.exit(main())
