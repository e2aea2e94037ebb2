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
DIR/table.json (a list of {name, paper, value, error, low, high, error_kind,
converged, agrees, verdict, ...}), DIR/figures.json (each figure, whether it
has data, what is missing and the notes written on it) and DIR/index.html
(the page embedding both). A quantity whose estimator is not in the results
file is still drawn as a figure with a "not measured" note and its table
entry has value null and agrees null. A row whose error is not converged,
NaN or missing has agrees null ("undetermined"); the interval a row shows is
the one that decides it. Errors: one line on stderr, "granular report: FILE:
what", exit code 1.
"""

import argparse
import html
import json
import math
import os
import statistics
import sys
import textwrap
import tomllib

import numpy as np

try:
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
except ImportError as exc:  # pragma: no cover - environment problem
    print(f"granular report: {sys.executable}: cannot import {exc.name} "
          "(install Debian's python3-matplotlib python3-h5py python3-numpy)", file=sys.stderr)
    sys.exit(1)

HEX_CLOSE_PACKING = math.pi / (2.0 * math.sqrt(3.0))  # 0.9069, 2-D hexagonal close packing
WALL_MARGIN = 5.0  # radii: the "bulk" excludes 2.5 mean diameters next to each side wall
INTERVAL_Z = 1.6448536269514722  # 90% two-sided, the fit library's default level
PAPER_ALPHA = (2.75, 0.05)  # Eq. 2, Fig. 2b: replaced by the reference file's [alpha] value and error in main()
PAPER_OFFSET = 4.0          # the paper's power law drawn this factor above the fit in Fig. 2b

# Units of the scene (docs/physics.md): length in mean grain radii, mass in grain masses,
# time in sqrt(radius/|g|) at |g| = 1.
U_LEN = "radius"
U_VEL = "radius/time"
U_STRESS = "mass/time$^2$"
U_FORCE_DENS = "mass/(radius time$^2$)"


class ReportError(Exception):
    """One line for the user (the tool prefixes "granular report: ")."""


def replace_file(path, text):
    """Writes text to PATH.tmp (write, flush, fsync, close each checked), then renames it over PATH: on any
    failure PATH.tmp is removed, PATH is left as it was and ReportError says "PATH: cause"."""
    tmp = path + ".tmp"
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.remove(tmp)
        except OSError:
            pass
        cause = (exc.strerror or str(exc)).lower()
        raise ReportError(f"{path}: {cause} (writing {tmp}; {path} is unchanged)")


def to_str(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.shape == ():
        return to_str(v[()])
    return v


def attr_value(v):
    """An attribute as a plain Python value. Results files of format 2 store /run attributes and
    options with their type (int, float, bool, or a 1-D array of numbers); format 1 stored every
    one as a string ("10000000", "25,150"). Both come out the same way here: strings as str,
    numbers as int / float, arrays as lists."""
    v = to_str(v)
    if isinstance(v, np.ndarray):
        return [attr_value(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def as_text(v):
    """The text form of a typed or string-valued attribute (lists joined with ',')."""
    v = attr_value(v)
    if isinstance(v, list):
        return ",".join(as_text(x) for x in v)
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def numbers(v):
    """A list of numbers from a typed list, a single number, or a comma-separated string."""
    v = attr_value(v)
    if isinstance(v, list):
        return [float(x) for x in v]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return [float(v)]
    return [float(x) for x in str(v).split(",") if x.strip() != ""]


def file_kind(f):
    """'stream', 'checkpoint', 'results' or None: the markers granular::io::file_kind reads
    (docs/format.md)."""
    fmt = to_str(f.attrs.get("format", ""))
    if fmt == "granular-results":
        return "results"
    if fmt == "granular-checkpoint":
        return "checkpoint"
    if "h5md/modules/granular_events" in f:
        return "stream"
    return None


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
        kind = file_kind(self.f)
        if kind == "stream":
            raise ReportError(f"{path}: this is an event stream, not a results file: run `granular estimate "
                              f"{path} --estimators NAMES --out RESULTS.h5` to measure on it")
        if kind == "checkpoint":
            raise ReportError(f"{path}: this is a checkpoint, not a results file: run `granular run --resume "
                              f"{path} --estimators NAMES --out RESULTS.h5` to continue the run and measure")
        if fmt != "granular-results":
            what = f"attribute format = {fmt!r}" if fmt else "no attribute format"
            raise ReportError(f"{path}: not a granular results file ({what}; "
                              "granular run --estimators ... --out FILE writes one)")
        self.scene = {k: attr_value(v) for k, v in self.f["scene"].attrs.items()} if "scene" in self.f else {}
        self.run = {k: attr_value(v) for k, v in self.f["run"].attrs.items()} if "run" in self.f else {}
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

    def conv(self, est, name):
        """The block-averaging flag `name_converged` (1: the error converged) as an array of 0/1, or
        None when the file has none (an array without an error, or a file older than the flags)."""
        if not self.has(est, name + "_converged"):
            return None
        return np.asarray(self.f[f"estimators/{est}/results"][name + "_converged"][()], dtype=float)

    def option(self, est, key):
        """The option's value: typed (int, float, bool, list of numbers) in format 2 files, a
        string in format 1 files; numbers() and as_text() read either."""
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

    def slice_label(self, est, height):
        """'y = 100 (rows 99.0-101.0, 2 thick)': the slice nearest `height` and the band of y its
        cells cover (the estimator's grid rows overlapping [y - w/2, y + w/2], w its slice_width;
        w = 0: the one row containing y)."""
        i, _ = self.slice_index(est, height)
        y = height if i is None else float(self.arr(est, "slice_y")[0][i])
        try:
            nx, ny = (int(v) for v in numbers(self.option(est, "cells")))
            reg = self.option(est, "region")
            if reg:
                y0, y1 = numbers(reg)[2:4]
            else:
                y0, y1 = 0.0, float(self.scene.get("height", "nan"))
            w = float(self.option(est, "slice_width") or 0.0)
        except (TypeError, ValueError):
            return f"y = {y:g}"
        dy = (y1 - y0) / ny
        if not (dy > 0 and math.isfinite(dy)):
            return f"y = {y:g}"
        first = math.floor((y - w / 2 - y0) / dy) if w > 0 else math.floor((y - y0) / dy)
        last = (math.ceil((y + w / 2 - y0) / dy) - 1) if w > 0 else first
        first, last = max(first, 0), min(max(last, first), ny - 1)
        lo, hi = y0 + first * dy, y0 + (last + 1) * dy
        return f"y = {y:g} (rows {lo:.4g}–{hi:.4g}, {hi - lo:.3g} thick)"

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

class PointStats:
    """What the figure being drawn shows: its points, those without an error bar (NaN error) and
    those whose error did not converge (the estimators' `X_converged` = 0) or whose convergence the
    file does not say, and fitted lines whose error did not converge. `Figures.save` turns it into
    the notes written on the figure."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.drawn = self.no_error = self.unconverged = self.unknown = 0
        self.fits = []  # "fitted alpha: why"

    def add(self, y, e, c):
        y = np.asarray(y, dtype=float)
        ok = np.isfinite(y)
        self.drawn += int(ok.sum())
        if e is None:
            self.no_error += int(ok.sum())
            return
        e = np.broadcast_to(np.asarray(e, dtype=float), y.shape)
        self.no_error += int((ok & ~np.isfinite(e)).sum())
        if c is None:
            self.unknown += int((ok & np.isfinite(e)).sum())
        else:
            c = np.broadcast_to(np.asarray(c, dtype=float), y.shape)
            self.unconverged += int((ok & (c != 1)).sum())

    def notes(self, quick):
        n = []
        if quick:
            n.append("quick run: short statistics, not the paper's (tools/reproduce.sh --quick)")
        if self.unconverged:
            n.append(f"errors not converged at {self.unconverged} of {self.drawn} points: run longer")
        if self.unknown:
            n.append(f"error convergence unknown at {self.unknown} of {self.drawn} points (no *_converged in the file)")
        if self.no_error:
            n.append(f"hollow markers: {self.no_error} points without an error bar (NaN: one window or too few samples)")
        n += self.fits
        return n


STATS = PointStats()


class Figures:
    def __init__(self, out, quick=False):
        self.out = out
        self.quick = quick
        self.items = []

    def new(self, size=(5.0, 3.6)):
        STATS.reset()
        fig, ax = plt.subplots(figsize=size, dpi=110)
        return fig, ax

    def save(self, fig, name, title, caption, missing):
        path = os.path.join(self.out, name)
        notes = STATS.notes(self.quick)
        for ax in fig.axes:
            readable_log_axes(ax)
        # The caption (black) and the notes (orange, bold) are written on the figure itself, below
        # the axes, so that a copied PNG keeps them; wrapped to the figure's width (about 17
        # 7-point characters per inch, 15 bold).
        cap = textwrap.wrap(f"{title}. {caption}", max(30, int(17 * fig.get_figwidth())))
        width = max(30, int(15 * fig.get_figwidth()))
        lines = [w for n in notes for w in textwrap.wrap(n, width, subsequent_indent="  ")]
        line = 0.125 / fig.get_figheight()  # one 7-point line, in figure fractions
        # Room for the caption under the axes: the figure grows rather than the axes shrink.
        grow = line * (len(cap) + len(lines) + 0.5)
        h0 = fig.get_figheight()
        fig.set_figheight(h0 / max(0.35, 1.0 - grow))
        bottom_text = 1.0 - h0 / fig.get_figheight()  # figure fraction taken by the text
        fig.tight_layout(rect=(0.0, bottom_text, 1.0, 1.0))
        line = 0.125 / fig.get_figheight()
        if lines:
            fig.text(0.01, 0.005, "\n".join(lines), ha="left", va="bottom", fontsize=7, color="darkorange",
                     weight="bold")
        fig.text(0.01, 0.005 + line * len(lines), "\n".join(cap), ha="left", va="bottom", fontsize=7,
                 color="black")
        fig.savefig(path)
        plt.close(fig)
        converged = STATS.unconverged == 0 and STATS.unknown == 0 and STATS.no_error == 0 and not STATS.fits
        self.items.append({"file": name, "title": title, "caption": caption,
                           "measured": not missing, "missing": missing,
                           "converged": bool(converged and not missing), "quick": self.quick, "notes": notes})
        STATS.reset()


def readable_log_axes(ax):
    """A log axis spanning less than three decades gets labels at 1, 2 and 5 times each power of
    ten written as plain numbers (matplotlib's default labels only the powers, so a short axis
    shows one label or none)."""
    for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        if axis.get_scale() != "log" or not (lo > 0 and hi > lo):
            continue
        if math.log10(hi / lo) < 3.0:
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
            axis.set_minor_formatter(NullFormatter())


def note_missing(ax, missing):
    ax.text(0.5, 0.5, "not measured:\n" + "\n".join(missing), transform=ax.transAxes, ha="center",
            va="center", color="firebrick", fontsize=9, wrap=True,
            bbox=dict(boxstyle="round", fc="white", ec="firebrick"))


def hollow(ax, x, y, color, marker="o", ms=4):
    """Points without an error bar: hollow markers (never a zero-length bar), one legend entry per axes."""
    if not np.any(np.isfinite(y)):
        return
    first = not getattr(ax, "_granular_hollow", False)
    ax.plot(x, y, marker, ls="none", mfc="none", mec=color, ms=ms,
            label="no error bar (NaN)" if first else None)
    ax._granular_hollow = True


def band(ax, x, y, e, label, style="-", color=None, marker=None, conv=None):
    """y(x) with a ±e band; points whose e is NaN get no band (a gap) and a hollow marker."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    line, = ax.plot(x, y, style, color=color, marker=marker, ms=3, label=label)
    STATS.add(y, e, conv)
    if e is not None:
        e = np.asarray(e, dtype=float)
        if np.any(np.isfinite(e)):
            ax.fill_between(x, y - e, y + e, color=line.get_color(), alpha=0.25, lw=0)  # NaN: left out
        bad = np.isfinite(y) & ~np.isfinite(e)
        if bad.any():
            hollow(ax, x[bad], y[bad], line.get_color())
    return line


def points(ax, x, y, e, conv, fmt, label, ms=4, color=None, **kw):
    """Points with ±e error bars where e is finite, hollow markers where it is NaN."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    e = np.full_like(y, np.nan) if e is None else np.asarray(e, dtype=float)
    STATS.add(y, e, conv)
    good = np.isfinite(e)
    h = ax.errorbar(x[good], y[good], yerr=e[good], fmt=fmt, ms=ms, label=label, color=color, **kw)
    c = h[0].get_color()
    if (~good).any():
        hollow(ax, x[~good], y[~good], c, marker=fmt, ms=ms)
    return h


def at(c, *index):
    """c[index], or None when c is None."""
    return None if c is None else c[index]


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
    out = {"x": res.arr(est, "x")[0], "conv": {}}
    for n in names:
        v, e = res.arr(est, n)
        out[n] = (v[i], e[i])
        c = res.conv(est, n)
        out["conv"][n] = None if c is None or c.shape != v.shape else c[i]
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
                c = s["conv"][arr]
                if comp is not None:
                    v, e, c = v[..., comp], e[..., comp], at(c, ..., comp)
                band(ax, s["x"], v, e, label, style, conv=c)
            ax.legend(fontsize=8)
        else:
            note_missing(ax, missing)
        ax.set_xlabel(f"x [{U_LEN}]")
        ax.set_ylabel(ylabel)
        ax.set_title(f"across the chute, slice {res.slice_label('profiles', height)}", fontsize=9)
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
        points(ax, xi, c, e, r.conv("correlation", "cvx_norm"), marker, f"W = {r.width():g}", capsize=2, lw=0.8)
        drawn += 1
    if drawn:
        ax.axhline(0, color="gray", lw=0.5)
        ax.axvline(0, color="gray", lw=0.5)
        ax.text(0.02, 0.03, "normalised by the variance at $x_0$; distinct pairs only ($i \\neq j$),\n"
                "so the value at $\\xi = 0$ is below 1 (docs/estimators.md, correlation)",
                transform=ax.transAxes, fontsize=6.5, color="0.3", va="bottom")
        ax.legend(fontsize=8)
    if missing:
        note_missing(ax, missing)
    ax.set_xlabel(r"$(x - x_0)/W$")
    ax.set_ylabel(r"$\langle \delta v_x(x_0)\,\delta v_x(x)\rangle_{i\neq j}$ / $\langle \delta v_x(x_0)^2\rangle$")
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
    STATS.reset()
    fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(9.0, 3.6), dpi=110)
    if not missing:
        x = res.arr("free-times", f"{kind}_edges")[0]
        d, de = res.arr("free-times", f"{kind}_density")
        de = de if de is not None else np.full_like(d, np.nan)
        centres = np.sqrt(x[:-1] * x[1:])
        ok = (centres > 0) & np.isfinite(d) & (d > 0)
        dc = res.conv("free-times", f"{kind}_density")
        points(ax, centres[ok], d[ok], de[ok], None if dc is None else dc[ok], "o", "measured (±1 s.e.)", ms=3, lw=0.8)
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
            a_conv = fit.get(alpha_key + "_converged", False)
            if not a_conv:
                STATS.fits.append(f"fitted {alpha_key}: error not converged ({fit.get(alpha_key + '_why', 'unknown')})")
            ax.plot(xs, amp(a) * (xs / xmin) ** (-a), "r-", zorder=3,
                    label=rf"fit $\propto {sym}^{{-\alpha}}$, $\alpha$ = {a:.2f} (${sym} \geq$ {xmin:.3g})"
                    + ("" if a_conv else ", error not converged"))
            # The paper's line, offset by a factor PAPER_OFFSET so that it is not hidden under the fit
            # (the paper gives the exponent, not the normalisation).
            pa, pe = PAPER_ALPHA
            ax.plot(xs, PAPER_OFFSET * amp(pa) * (xs / xmin) ** (-pa), "k--", lw=1.0, zorder=4,
                    label=rf"paper $\alpha$ = {pa:g} ± {pe:g} (×{PAPER_OFFSET:g}, offset to be seen)")
            ax.axvline(xmin, color="r", lw=0.5, ls=":")
            ax.text(xmin, 0.02, f" fit window ${sym} \\geq$ {xmin:.3g}", transform=ax.get_xaxis_transform(),
                    color="r", fontsize=6.5, ha="left", va="bottom")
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
            sc = res.conv("free-times", f"{kind}_survival")
            points(ax_s, x[oks], sv[oks], se[oks], None if sc is None else sc[oks], "o", "measured", ms=2.5, lw=0.8,
                   color="gray")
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
                c = res.conv("diffusion", n)
                good = ok & (v > 0)
                if good.any():
                    band(ax, t[good], v[good], e[good], label, style, conv=None if c is None else c[good])
        if ax.lines:
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize=7, loc="lower right")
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
        band(ax, s["x"], v[:, 2], e[:, 2], r"$\sigma_{yy}$", conv=at(s["conv"]["slice_sigma"], slice(None), 2))
        ax.legend(fontsize=8)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(rf"$\sigma_{{yy}}$ [{U_STRESS}]")
    ax.set_title(f"slice {res.slice_label('stress', height)}", fontsize=9)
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
        handles.append(band(ax, s["x"], v[:, 1], e[:, 1], r"$\sigma_{yx}$ (left)",
                            conv=at(s["conv"]["slice_sigma"], slice(None), 1)))
    if q is not None:
        ax2 = ax.twinx()
        v, e = q["slice_q_q"]
        handles.append(band(ax2, q["x"], v[:, 1], e[:, 1], r"$\langle q_x q_y\rangle$ (right)", "--", color="tab:red",
                            conv=at(q["conv"]["slice_q_q"], slice(None), 1)))
        ax2.set_ylabel(r"$\langle q_x q_y\rangle$")
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper center")
    if missing:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(rf"$\sigma_{{yx}}$ [{U_STRESS}]")
    ax.set_title(f"slice {res.slice_label('stress', height)}", fontsize=9)
    figs.save(fig, "fig3b_sigma_xy.png", "Fig. 3b: σ_yx and the collision bias", "Shear stress (left axis) and "
              "<q_x q_y> over collisions (right axis, dashed); bands ±1 s.e.", missing)

    # 3c: rho g against the stress divergence; d_x sigma_xy (the paper's point: shear carries
    # the weight) drawn on its own. The cells within WALL_MARGIN of a wall are shaded and do not
    # set the y range (the walls' impulses and the columnar ordering make them large there).
    missing = []
    s = slice_arrays(res, "stress", ["slice_dx_sigma_xy", "slice_dy_sigma_yy", "slice_rho_g"], height, missing)
    fig, ax = figs.new(size=(5.6, 4.0))
    if s is not None:
        x = s["x"]
        rg, rge = s["slice_rho_g"]
        a, ae = s["slice_dx_sigma_xy"]
        b, be = s["slice_dy_sigma_yy"]
        cr, ca, cb = (s["conv"][n] for n in ("slice_rho_g", "slice_dx_sigma_xy", "slice_dy_sigma_yy"))
        band(ax, x, -rg, rge, r"$-\rho g_y$", conv=cr, color="k")
        band(ax, x, a + b, np.hypot(ae, be), r"$\partial_x\sigma_{xy}+\partial_y\sigma_{yy}$", ":", color="tab:blue",
             conv=None if ca is None or cb is None else np.minimum(ca, cb))
        band(ax, x, a, ae, r"$\partial_x\sigma_{xy}$ alone (shear)", "-", color="tab:red", conv=ca)
        band(ax, x, b, be, r"$\partial_y\sigma_{yy}$ alone", "-.", color="tab:green", conv=cb)
        W = res.width()
        bulk = np.abs(x) < W / 2 - WALL_MARGIN
        vals = np.concatenate([v[bulk] for v in (-rg, a + b, a, b)])
        errs = np.concatenate([e[bulk] for e in (rge, np.hypot(ae, be), ae, be)])
        good = np.isfinite(vals) & np.isfinite(errs)
        if good.any():
            lo, hi = np.min((vals - errs)[good]), np.max((vals + errs)[good])
            pad = 0.08 * (hi - lo if hi > lo else abs(hi) + 1e-12)
            ax.set_ylim(min(lo, 0.0) - pad, max(hi, 0.0) + pad)
        for edge in (-W / 2, W / 2 - WALL_MARGIN):
            ax.axvspan(edge, edge + WALL_MARGIN, color="0.85", zorder=0, lw=0)
        ax.plot([], [], "s", color="0.85", ms=8, label=f"wall cells (|x| > {W / 2 - WALL_MARGIN:g}): not in the range")
        ax.axhline(0, color="gray", lw=0.5)
        ax.legend(fontsize=6.5, ncol=2, loc="upper center", framealpha=0.85)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel(f"force density [{U_FORCE_DENS}]")
    ax.set_title(f"slice {res.slice_label('stress', height)}", fontsize=9)
    figs.save(fig, "fig3c_balance.png", "Fig. 3c: momentum balance", "The weight per area -ρ g_y and the "
              "stress divergence that carries it (Eq. 4 in the steady state: they are equal), with the shear part "
              "∂_x σ_xy and the pressure part ∂_y σ_yy drawn separately (the paper: shear carries most of the weight). "
              "The band of the sum adds the two errors in quadrature. Grey: the cells within "
              f"{WALL_MARGIN:g} radii of a wall, where the walls' impulses carry the rest of the weight (the "
              "stress estimator's per-cell `balance` includes them; the central differences drawn here do not); "
              "they may leave the plotted range, which is set by the bulk cells.", missing)


def fig_heat(figs, res, height, fit):
    """Fig. 3d. Left: Q_x and the paper's -rho f_c (1/2) d_x<v^2> across the slice, with the fitted
    model c (-rho f_c d_x T) (c = kappa/(rho f_c), the inputs granular fit used: slice_rho_nu and
    slice_temperature_gradient_x) over the fit window, its band +-1 sigma of c. Right: Q_x against
    -rho f_c d_x T cell by cell, with the line through the origin of slope c, its band, chi2/ndf
    and the window; the paper's kappa = rho f_c is slope 1."""
    missing = []
    s = slice_arrays(res, "energy", ["slice_heat_flux_collisional", "slice_fourier_paper"], height, missing)
    m = slice_arrays(res, "energy", ["slice_rho_nu", "slice_temperature_gradient_x"], height, [])
    STATS.reset()
    fig, (ax, ax_r) = plt.subplots(1, 2, figsize=(9.6, 3.8), dpi=110)
    k = fit.get("kappa_over_rho_fc")
    if s is not None:
        x = s["x"]
        q, qe = s["slice_heat_flux_collisional"]
        q, qe = q[:, 0], qe[:, 0]
        band(ax, x, q, qe, r"$Q_x$", conv=at(s["conv"]["slice_heat_flux_collisional"], slice(None), 0))
        v, e = s["slice_fourier_paper"]
        band(ax, x, v[:, 0], e[:, 0], r"$-\rho f_c\,\frac{1}{2}\partial_x\langle v^2\rangle$ (paper)", ":",
             conv=at(s["conv"]["slice_fourier_paper"], slice(None), 0))
        ax.axhline(0, color="gray", lw=0.5)
        if k is not None and m is not None:
            k_conv = fit.get("kappa_over_rho_fc_converged", False)
            if not k_conv:
                STATS.fits.append("fitted κ/(ρ f_c): error not converged ("
                                  + fit.get("kappa_over_rho_fc_why", "unknown") + ")")
            ks = fit.get("kappa_over_rho_fc_sigma")
            rn, rne = m["slice_rho_nu"]
            g, ge = m["slice_temperature_gradient_x"]
            f = -rn * g                              # -rho f_c d_x T, what granular fit used
            fe = np.hypot(rne * g, rn * ge)
            if fit.get("kappa_over_rho_fc_source", "").startswith("report's fallback"):
                f, fe = v[:, 0], e[:, 0]             # what the report's own fit used (fallback_kappa)
            lo, hi = fit.get("kappa_window", (-np.inf, np.inf))
            inw = (x >= lo) & (x <= hi) & np.isfinite(f)
            chi = fit.get("kappa_chi2"), fit.get("kappa_ndf")
            chi_txt = f", $\chi^2$/ndf = {chi[0]:.3g}/{chi[1]:d}" if chi[0] is not None and chi[1] else ""
            lab = (rf"fit $c\,(-\rho f_c\partial_x T)$, $c = \kappa/\rho f_c$ = {k:.3f}"
                   + (f" ± {ks:.2g}" if ks is not None else "") + chi_txt + ("" if k_conv else " (not converged)"))
            if inw.any():
                xs = x[inw]
                ax.plot(xs, k * f[inw], "r-", lw=1.2, zorder=3, label=lab)
                if ks is not None:
                    ax.fill_between(xs, (k - ks) * f[inw], (k + ks) * f[inw], color="r", alpha=0.2, lw=0)
                ax.axvline(xs.min(), color="r", lw=0.5, ls="--")
                ax.axvline(xs.max(), color="r", lw=0.5, ls="--")
            # Right: the relation itself, cell by cell.
            ok = np.isfinite(f) & np.isfinite(q)
            inw_ok = ok & inw & np.isfinite(qe)
            qconv = at(s["conv"]["slice_heat_flux_collisional"], slice(None), 0)
            ax_r.errorbar(f[ok & ~inw], q[ok & ~inw], xerr=fe[ok & ~inw], yerr=qe[ok & ~inw], fmt="o", ms=3,
                          mfc="none", color="gray", lw=0.6, label="cells outside the fit window")
            points(ax_r, f[inw_ok], q[inw_ok], qe[inw_ok], None if qconv is None else qconv[inw_ok], "o",
                   f"cells in the window x ∈ [{x[inw].min():.3g}, {x[inw].max():.3g}]" if inw.any() else "cells",
                   ms=3, lw=0.6, color="tab:blue", xerr=fe[inw_ok])
            if ok.any():
                span = np.array([min(0.0, np.nanmin(f[ok])), max(0.0, np.nanmax(f[ok]))])
                fs = np.linspace(span[0], span[1], 50)
                ax_r.plot(fs, k * fs, "r-", label=lab.replace(r"fit $c\,(-\rho f_c\partial_x T)$, ", "fit: "))
                if ks is not None:
                    ax_r.fill_between(fs, (k - ks) * fs, (k + ks) * fs, color="r", alpha=0.2, lw=0)
                ax_r.plot(fs, fs, "k--", lw=0.8, label=r"paper: $\kappa = \rho f_c$ (slope 1)")
            ax_r.axhline(0, color="gray", lw=0.5)
            ax_r.axvline(0, color="gray", lw=0.5)
            ax_r.legend(fontsize=6.5)
        elif k is None:
            ax_r.text(0.5, 0.5, "no fit of κ/(ρ f_c)", transform=ax_r.transAxes, ha="center", va="center",
                      color="gray")
        else:
            ax_r.text(0.5, 0.5, "the file lacks slice_rho_nu or slice_temperature_gradient_x", transform=ax_r.transAxes,
                      ha="center", va="center", color="gray", fontsize=8, wrap=True)
        ax.legend(fontsize=6.5)
    else:
        note_missing(ax, missing)
    ax.set_xlabel(f"x [{U_LEN}]")
    ax.set_ylabel("heat flux [mass radius/time$^3$]")
    ax.set_title(f"slice {res.slice_label('energy', height)}", fontsize=9)
    ax_r.set_xlabel(r"$-\rho f_c\,\partial_x T$ [mass radius/time$^3$]")
    ax_r.set_ylabel(r"$Q_x$ [mass radius/time$^3$]")
    ax_r.set_title("Fourier's law cell by cell", fontsize=9)
    figs.save(fig, "fig3d_heat_flux.png", "Fig. 3d: heat flux", "Left: Q_x = F_x + (σ·v)_x across the slice and "
              "the paper's Fourier law -ρ f_c ½∂_x<v²> (f_c per grain: ρν, docs/estimators.md); red: the fitted "
              "c·(-ρ f_c ∂_x T) over the fit window (dashed lines), band ±1σ of c = κ/(ρ f_c) "
              f"({fit.get('kappa_over_rho_fc_source', 'no fit')}). Right: Q_x against -ρ f_c ∂_x T per cell, the "
              "fitted line through the origin with its band, χ²/ndf of the fit, and the paper's κ = ρ f_c "
              "(slope 1). Bands and bars ±1 s.e.", missing)


def fig_paper(figs, res, fit, height, curves, curves_path):
    """The paper's curves, as far as it states them in numbers (data/reference/
    denniston-li-1999-curves.toml: exponents, slopes, quoted values), over ours: N(tau) and N(l)
    with tau^-2.75 +- 0.05 (band: the exponent's error), <|x(t) - x(0)|> with t^1/2 and 'of order
    1 radius', and Q_x against -rho f_c d_x T with kappa = rho f_c."""
    STATS.reset()
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 7.0), dpi=110)
    missing = []
    by = {}
    for c in curves:
        by.setdefault((c.get("estimator"), c.get("array")), []).append(c)
    panels = ((axes[0, 0], "tau", "alpha", "τ [time]", r"$N(\tau)$ [1/time]"),
              (axes[0, 1], "path", "path_alpha", f"l [{U_LEN}]", f"$N(l)$ [1/{U_LEN}]"))
    for ax, kind, key, xl, yl in panels:
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        if not res.has("free-times", f"{kind}_density"):
            ax.text(0.5, 0.5, "not measured (free-times)", transform=ax.transAxes, ha="center", color="firebrick")
            missing.append(f"{res.path} has no free-times {kind}_density")
            continue
        x = res.arr("free-times", f"{kind}_edges")[0]
        d, de = res.arr("free-times", f"{kind}_density")
        cx = np.sqrt(x[:-1] * x[1:])
        ok = (cx > 0) & np.isfinite(d) & (d > 0)
        dc = res.conv("free-times", f"{kind}_density")
        points(ax, cx[ok], d[ok], de[ok], None if dc is None else dc[ok], "o", "ours (±1 s.e.)", ms=2.5, lw=0.6,
               color="tab:blue")
        for c in by.get(("free-times", f"{kind}_density"), []):
            xmin = fit.get(key + "_xmin")
            if not ok.any():
                break
            x0 = xmin if xmin is not None and cx[ok].min() <= xmin <= cx[ok].max() else float(np.median(cx[ok]))
            y0 = float(np.exp(np.interp(np.log(x0), np.log(cx[ok]), np.log(d[ok]))))
            xs = np.geomspace(x0, cx[ok].max(), 40)
            a, ae = float(c["exponent"]), float(c.get("exponent_error", 0.0))
            ax.plot(xs, y0 * (xs / x0) ** a, "k--", lw=1.6, zorder=5, label=f"paper: $\\propto x^{{{a:g}}}$ ± {ae:g} "
                    f"(through ours at x = {x0:.3g})")
            if ae > 0:
                ax.fill_between(xs, y0 * (xs / x0) ** (a - ae), y0 * (xs / x0) ** (a + ae), color="k", alpha=0.2,
                                lw=0, zorder=4)
        if ok.any():
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.legend(fontsize=6.5)
        ax.set_title(f"Fig. 2b: {'free times' if kind == 'tau' else 'free paths'}", fontsize=9)
    ax = axes[1, 0]
    ax.set_xlabel("t [time]")
    ax.set_ylabel(rf"$\langle|x(t)-x(0)|\rangle$ [{U_LEN}]")
    ax.set_title("Fig. 2c: single-grain lateral motion", fontsize=9)
    if res.has("diffusion", "mean_abs_dx"):
        t = res.arr("diffusion", "lag")[0]
        v, e = res.arr("diffusion", "mean_abs_dx")
        good = (t > 0) & np.isfinite(v) & (v > 0)
        if res.has("diffusion", "tracers"):
            n_t = np.asarray(res.arr("diffusion", "tracers")[0], dtype=float)
            if n_t.size == t.size and n_t.size > 1 and n_t[1] > 0:
                good = good & (n_t >= 0.1 * n_t[1])
        if good.any():
            band(ax, t[good], v[good], e[good], "ours (±1 s.e.)", color="tab:blue",
                 conv=None if res.conv("diffusion", "mean_abs_dx") is None else res.conv("diffusion", "mean_abs_dx")[good])
            ts = t[good]
            for c in by.get(("diffusion", "mean_abs_dx"), []):
                if c.get("relation") == "power":
                    a = float(c["exponent"])
                    t1, y1 = ts[-1], v[good][-1]
                    xs = np.geomspace(ts[0], t1, 40)
                    ax.plot(xs, y1 * (xs / t1) ** a, "k-.", lw=1.0,
                            label=f"paper: $\\propto t^{{{a:g}}}$ (long times; through ours at t = {t1:.3g})")
                elif c.get("relation") == "level":
                    val, fac = float(c["value"]), float(c.get("factor", 1.0))
                    ax.axhline(val, color="k", lw=0.8, ls=":")
                    ax.axhspan(val / fac, val * fac, color="k", alpha=0.07, lw=0,
                               label=f"paper: 'of order {val:g} radius' (band: ×/÷{fac:g})")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize=6.5)
    else:
        ax.text(0.5, 0.5, "not measured (diffusion)", transform=ax.transAxes, ha="center", color="firebrick")
        missing.append(f"{res.path} has no diffusion")
    ax = axes[1, 1]
    ax.set_xlabel(r"$-\rho f_c\,\partial_x T$ [mass radius/time$^3$]")
    ax.set_ylabel(r"$Q_x$ [mass radius/time$^3$]")
    ax.set_title(f"Fig. 3d: Fourier's law, slice {res.slice_label('energy', height)}", fontsize=9)
    m = slice_arrays(res, "energy", ["slice_heat_flux_collisional", "slice_rho_nu", "slice_temperature_gradient_x"],
                     height, [])
    if m is not None:
        q, qe = m["slice_heat_flux_collisional"]
        q, qe = q[:, 0], qe[:, 0]
        rn, rne = m["slice_rho_nu"]
        g, ge = m["slice_temperature_gradient_x"]
        f, fe = -rn * g, np.hypot(rne * g, rn * ge)
        ok = np.isfinite(f) & np.isfinite(q) & np.isfinite(qe)
        qc = at(m["conv"]["slice_heat_flux_collisional"], slice(None), 0)
        points(ax, f[ok], q[ok], qe[ok], None if qc is None else qc[ok], "o", "ours, cell by cell (±1 s.e.)", ms=3,
               lw=0.6, color="tab:blue", xerr=fe[ok])
        if ok.any():
            fs = np.linspace(min(0.0, f[ok].min()), max(0.0, f[ok].max()), 20)
            for c in by.get(("energy", None), []):
                ax.plot(fs, float(c["value"]) * fs, "k--", lw=1.0, label=rf"paper: $\kappa = \rho f_c$ (slope {c['value']:g})")
            k = fit.get("kappa_over_rho_fc")
            if k is not None and not fit.get("kappa_over_rho_fc_source", "").startswith("report's fallback"):
                ax.plot(fs, k * fs, "r-", lw=1.0, label=f"our fit (granular fit): slope {k:.3f}")
        ax.axhline(0, color="gray", lw=0.5)
        ax.axvline(0, color="gray", lw=0.5)
        ax.legend(fontsize=6.5)
    else:
        ax.text(0.5, 0.5, "not measured (energy slices)", transform=ax.transAxes, ha="center", color="firebrick")
        missing.append(f"{res.path} has no energy slices with slice_rho_nu")
    figs.save(fig, "fig_paper.png", "The paper's stated curves over ours",
              "Denniston & Li give their curves as exponents, slopes and quoted values, not as data (the figure "
              f"files are not in the paper's source): those numbers ({os.path.basename(curves_path)}, each with "
              "its sentence) drawn over our measurements. A power law without a stated prefactor goes through our "
              "curve at the point named in the legend (our choice); grey bands: the paper's stated error or "
              "'of order' range.", [] if len(missing) < 4 else missing)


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
    level = finite_or_none(raw.get("level"))
    level = level if level is not None and 0 < level < 1 else 0.9
    z = statistics.NormalDist().inv_cdf(0.5 + level / 2)
    fit["level"], fit["z"] = level, z
    conv = raw.get("convergence") if isinstance(raw.get("convergence"), dict) else {}
    for key in ("alpha", "path_alpha", "kappa_over_rho_fc"):
        v, lo, hi, sg = scalar_fit(raw, key)
        # granular fit's own verdict on the error (docs/cli.md "Converged flags"); a fit JSON
        # without it (an older granular fit) leaves the error's convergence unknown.
        if key + "_converged" in raw:
            fit[key + "_converged"] = raw[key + "_converged"] is True
            fit[key + "_why"] = str((conv.get(key) or {}).get("why", "")) if not fit[key + "_converged"] else ""
        else:
            fit[key + "_converged"] = False
            fit[key + "_why"] = f"the fit JSON has no {key}_converged (written by an older granular fit)"
        if key == "kappa_over_rho_fc" and v is not None and (lo is None or hi is None):
            k, klo, khi, _ = scalar_fit(raw, "kappa")
            if k and klo is not None and khi is not None:
                lo, hi = v * klo / k, v * khi / k
        if sg is None and lo is not None and hi is not None:
            sg = (hi - lo) / (2 * z)
        if v is not None:
            fit[key], fit[key + "_low"], fit[key + "_high"], fit[key + "_sigma"] = v, lo, hi, sg
            fit[key + "_source"] = f"granular fit ({os.path.basename(path)})"
    cond = (raw.get("fits") or {}).get("conductivity") if isinstance(raw.get("fits"), dict) else None
    if isinstance(cond, dict):
        win = cond.get("window") or {}
        lo, hi = finite_or_none(win.get("x_lo")), finite_or_none(win.get("x_hi"))
        fit["kappa_window"] = (-np.inf if lo is None else lo, np.inf if hi is None else hi)
        ratio = cond.get("kappa_over_rho_fc") or {}
        if finite_or_none(ratio.get("chi2")) is not None and isinstance(ratio.get("ndf"), int):
            fit["kappa_chi2"], fit["kappa_ndf"] = float(ratio["chi2"]), int(ratio["ndf"])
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
                fit[key + "_converged"] = False
                fit[key + "_why"] = ("the report's fallback fit: its error, (alpha - 1)/sqrt(n) at fixed x_min with "
                                     "the flights taken as independent, is not a converged error")
    if "kappa_over_rho_fc" not in fit:
        r = fallback_kappa(res, height)
        if r is not None:
            fit["kappa_over_rho_fc"], fit["kappa_over_rho_fc_sigma"] = r[:2]
            fit["kappa_chi2"], fit["kappa_ndf"], fit["kappa_window"] = r[2:]
            fit["kappa_over_rho_fc_low"] = r[0] - INTERVAL_Z * r[1]
            fit["kappa_over_rho_fc_high"] = r[0] + INTERVAL_Z * r[1]
            fit["kappa_over_rho_fc_source"] = (f"report's fallback: least squares of Q_x on -rho f_c d_x T "
                                               f"across the slice y = {height:g} (bulk); {why}")
            fit["kappa_over_rho_fc_converged"] = False
            fit["kappa_over_rho_fc_why"] = ("the report's fallback fit: least squares without the errors of "
                                            "rho f_c d_x T, not a converged error")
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
    k = float(np.sum(w * q[ok] * f[ok]) / sff)
    chi2 = float(np.sum(w * (q[ok] - k * f[ok]) ** 2))
    lim = res.width() / 2 - WALL_MARGIN
    return k, float(1.0 / math.sqrt(sff)), chi2, int(ok.sum()) - 1, (-lim, lim)


# --- the table -------------------------------------------------------------------------

def target(ref):
    """The set of values the reference entry's rule accepts, as (low, high), for the rules that
    compare a number with limits (abs, factor, greater); None for the others."""
    rule, p = ref.get("rule"), ref.get("value")
    if rule == "abs":
        t = float(ref["tolerance"])
        return p - t, p + t
    if rule == "factor":
        f = float(ref["factor"])
        return (p / f, p * f) if p > 0 else (math.inf, -math.inf)  # nothing accepted
    if rule == "greater":
        return float(ref["threshold"]), math.inf
    return None


def agrees(ref, value, error, low, high, exact):
    """The reference entry's rule (its `rule` field, docs/validation.md), decided with the row's
    shown error and interval. Returns (agrees, why): agrees is True, False or None (undetermined:
    no value, no rule, or the interval straddles the rule's limit); `why` says why when None.

    exact: the value is a count of this run, without a statistical error; the rule is applied to it.
    Otherwise the caller has already refused rows whose error is missing or not converged."""
    rule = ref.get("rule")
    p = ref.get("value")
    if value is None:
        return None, "not measured"
    if rule is None or rule == "none":
        return None, "no rule"
    if rule == "sigma":
        if error is None:
            return None, "no error"
        comb = math.hypot(error, float(ref.get("error", 0.0)))
        return abs(value - p) < float(ref.get("sigmas", 2.0)) * comb, ""
    if rule == "interval":
        if low is None or high is None:
            return None, "no interval"
        return low <= p <= high, ""
    t = target(ref)
    if t is None:
        raise ReportError(f"reference entry rule = {rule!r}: not one of sigma, interval, abs, factor, greater, none")
    lo_ok, hi_ok = t
    accepts = (lambda x: lo_ok < x) if rule == "greater" else (lambda x: lo_ok <= x <= hi_ok)
    if exact:
        return accepts(value), ""
    if low is None or high is None:
        return None, "no interval"
    # The whole interval inside the accepted set: yes; none of it: no; else undetermined.
    inside = accepts(low) and accepts(high)
    outside = (high <= lo_ok) if rule == "greater" else (high < lo_ok or low > hi_ok)
    if inside:
        return True, ""
    if outside:
        return False, ""
    return None, "the interval straddles the rule's limit: run longer"


def conv_of(res, est, name, index):
    """(converged, why) of `name`'s error at `index` (the estimators' `name_converged`)."""
    c = res.conv(est, name)
    if c is None:
        return False, f"{est} has no {name}_converged: the error's convergence is unknown"
    try:
        ok = np.all(np.asarray(c[index]) == 1)
    except IndexError:
        return False, f"{est}.{name}_converged has another shape than {name}"
    return bool(ok), "" if ok else f"{est}.{name}: block averaging did not converge (run longer)"


def slice_bulk_mean(res, est, name, height, comp=None):
    """Mean over the bulk cells (|x| < W/2 - 5) of a slice, with its error and whether that error
    converged: (value, error, why_missing, converged, why_not_converged). The estimators compute
    `slice_bulk_<name>` themselves (the same columns), whose block-averaged error accounts for the
    correlation between neighbouring cells; files without it fall back to the mean of the cells'
    errors (the fully correlated, conservative bound), converged when every bulk cell's is."""
    bulk_name = name.replace("slice_", "slice_bulk_", 1)
    if comp is None and res.has(est, bulk_name):
        i, why = res.slice_index(est, height)
        if i is None:
            return None, None, why, False, why
        v, e = res.arr(est, bulk_name)
        if np.isfinite(v[i]):
            ok, cwhy = conv_of(res, est, bulk_name, i)
            return float(v[i]), finite_or_none(e[i]), None, ok, cwhy
    miss = []
    s = slice_arrays(res, est, [name], height, miss)
    if s is None:
        return None, None, "; ".join(miss), False, "; ".join(miss)
    v, e = s[name]
    c = s["conv"][name]
    if comp is not None:
        v, e, c = v[..., comp], e[..., comp], at(c, ..., comp)
    bulk = (np.abs(s["x"]) < res.width() / 2 - WALL_MARGIN) & np.isfinite(v)
    if not bulk.any():
        why = f"{est}.{name}: no finite bulk value at y = {height:g}"
        return None, None, why, False, why
    err = finite_or_none(np.nanmean(e[bulk]))
    if c is None:
        ok, cwhy = False, f"{est} has no {name}_converged: the error's convergence is unknown"
    else:
        bad = int(np.sum(c[bulk] != 1))
        ok, cwhy = bad == 0, "" if bad == 0 else f"{est}.{name}: {bad} of {int(bulk.sum())} bulk cells not converged"
    return float(np.mean(v[bulk])), err, None, ok, cwhy


def build_table(res, ref, fit, summary, height):
    """One row per reference entry. Statistical rows carry `converged` and decide `agrees` with the
    error and interval they show (`error_kind` says which); a row whose error is missing, NaN or
    not converged has agrees null ("undetermined"). Counts of the run (exact) have no error."""
    rows = []
    z = fit.get("z", INTERVAL_Z)
    level = fit.get("level", 0.9)

    def add(key, value, error=None, low=None, high=None, note=None, unit="", converged=False,
            converged_note="", error_kind="", exact=False):
        r = ref.get(key)
        if r is None:
            raise ReportError(f"reference file: no entry [{key}]")
        value, error = finite_or_none(value), finite_or_none(error)
        low, high = finite_or_none(low), finite_or_none(high)
        if exact:
            error, low, high, converged, converged_note = None, None, None, value is not None, ""
            error_kind = "exact: a count of this run, no statistical error"
        else:
            if value is None:
                converged, converged_note = False, converged_note or "not measured"
            elif error is None:
                converged, converged_note = False, "no finite error (NaN: one window, or too few samples)"
            if value is not None and error is not None and (low is None or high is None):
                low, high = value - z * error, value + z * error
                error_kind = (error_kind or "±1 s.e.") + f"; interval value ∓ {z:.3f} s.e. ({100 * level:g}%)"
        ag, why = agrees(r, value, error, low, high, exact)
        if not exact and value is not None and not converged:
            ag, why = None, "error not converged: " + (converged_note or "unknown")
        verdict = {True: "yes", False: "no", None: "undetermined"}[ag]
        if value is None:
            verdict = "not measured"
        elif ag is None and why == "no rule":
            verdict = "no rule"
        rows.append({
            "name": key,
            "description": r.get("description", ""),
            "paper": r.get("value"),
            "paper_error": r.get("error"),
            "value": value,
            "error": error,
            "low": low,
            "high": high,
            "unit": unit,
            "converged": bool(converged),
            "converged_note": "" if converged else converged_note,
            "error_kind": error_kind,
            "agrees": ag,
            "verdict": verdict,
            "agrees_note": why if ag is None else "",
            "rule": r.get("compare", ""),
            "where": r.get("where", ""),
            "note": note or "",
        })

    for key in ("alpha", "path_alpha"):
        if key in fit:
            note = fit[key + "_source"]
            if key == "alpha" and "alpha_p_value" in fit:
                note += f"; goodness-of-fit p = {fit['alpha_p_value']:.2f}"
            lo, hi = fit.get(key + "_low"), fit.get(key + "_high")
            if lo is not None and hi is not None:
                # One convention: the interval shown decides; its half-width / z is the error the
                # sigma rule uses (the asymptotic sigma at fixed x_min ignores the choice of x_min
                # and the correlation of a grain's flights, so it is only noted).
                err = (hi - lo) / (2 * z)
                kind = (f"{100 * level:g}% interval of granular fit ({key}_low, {key}_high: bootstrap over grains "
                        f"with x_min re-selected, or value ∓ z sigma without a bootstrap); error = its "
                        f"half-width / {z:.3f}; decides the rule")
                if fit.get(key + "_sigma") is not None:
                    note += f"; asymptotic sigma at fixed x_min {fit[key + '_sigma']:.3g} (not used)"
            else:
                err, kind = fit.get(key + "_sigma"), "±1 s.e. of the fit"
            add(key, fit[key], err, lo, hi, note, converged=fit.get(key + "_converged", False),
                converged_note=fit.get(key + "_why", ""), error_kind=kind)
        else:
            add(key, None, note="not measured: run with --estimators ...,free-times (and granular fit)")

    block = "±1 s.e. from block averaging over windows ({})"
    v, e, why, ok, cwhy = slice_bulk_mean(res, "profiles", "slice_packing_fraction", height)
    add("packing_fraction_over_close_packing", None if v is None else v / HEX_CLOSE_PACKING,
        None if e is None else e / HEX_CLOSE_PACKING,
        note=why or f"bulk mean of the area fraction at y = {height:g} (|x| < W/2 - {WALL_MARGIN:g}) / 0.9069",
        converged=ok, converged_note=cwhy, error_kind=block.format("profiles slice_bulk_packing_fraction_err"))

    v, e, why, ok, cwhy = slice_bulk_mean(res, "stress", "slice_dy_sigma_yy", height)
    rg, _, _, _, _ = slice_bulk_mean(res, "stress", "slice_rho_g", height)
    note = why or f"bulk mean at y = {height:g}"
    if v is not None and rg:
        note += f"; rho g_y = {rg:.4f} there, |g| = {math.hypot(float(res.scene.get('gravity_x', 0)), float(res.scene.get('gravity_y', -1))):g}"
    add("dy_sigma_yy", v, e, note=note, unit="mass/(length time^2)", converged=ok, converged_note=cwhy,
        error_kind=block.format("stress slice_bulk_dy_sigma_yy_err"))

    f, fe, _, fok, fwhy = slice_bulk_mean(res, "stress", "slice_shear_fraction", height)
    a, ae, why, aok, awhy = slice_bulk_mean(res, "stress", "slice_dx_sigma_xy", height)
    if f is not None:  # computed, with its error, by the stress estimator
        add("shear_carries_weight", f, fe, note=f"d_x sigma_xy / (-rho g_y), bulk mean at y = {height:g}",
            converged=fok, converged_note=fwhy, error_kind=block.format("stress slice_bulk_shear_fraction_err"))
    elif a is not None and rg:
        frac = a / -rg
        add("shear_carries_weight", frac, None if ae is None else ae / abs(rg),
            note=f"d_x sigma_xy / (-rho g_y), bulk mean at y = {height:g}", converged=aok, converged_note=awhy,
            error_kind=block.format("of d_x sigma_xy, rho g taken as exact"))
    else:
        add("shear_carries_weight", None, note=why or "no rho g")

    if "kappa_over_rho_fc" in fit:
        k = "kappa_over_rho_fc"
        add(k, fit[k], fit.get(k + "_sigma"), fit.get(k + "_low"), fit.get(k + "_high"), fit[k + "_source"],
            converged=fit.get(k + "_converged", False), converged_note=fit.get(k + "_why", ""),
            error_kind=(f"±1 s.e. of the fit (granular fit: ceres covariance of the errors-in-variables fit); "
                        f"{100 * level:g}% interval value ∓ {z:.3f} s.e. ({k}_low, {k}_high); the interval decides"))
    else:
        add("kappa_over_rho_fc", None, note="not measured: run with --estimators ...,energy --set slices=100")

    if res.has("diffusion", "exit_abs_dx"):
        v, e = res.arr("diffusion", "exit_abs_dx")
        ok, cwhy = conv_of(res, "diffusion", "exit_abs_dx", ())
        exits = finite_or_none(res.arr("diffusion", "exits")[0]) if res.has("diffusion", "exits") else None
        note = f"<|x(t) - x(0)|> at the tracers' exit from the column ({exits:g} exits)" if exits else \
            "<|x(t) - x(0)|> at the tracers' exit from the column"
        if finite_or_none(v) is None and res.has("diffusion", "mean_abs_dx"):
            # No tracer left the column in this run: the longest lag measured is a lower bound.
            t = res.arr("diffusion", "lag")[0]
            m, me = res.arr("diffusion", "mean_abs_dx")
            ok_lags = np.flatnonzero(np.isfinite(m))
            if ok_lags.size:
                v, e = m[ok_lags[-1]], me[ok_lags[-1]]
                ok, cwhy = conv_of(res, "diffusion", "mean_abs_dx", ok_lags[-1])
                note = (f"no tracer exited the column in this run: <|x(t) - x(0)|> at the longest lag, t = "
                        f"{t[ok_lags[-1]]:.3g}, a lower bound")
        add("lateral_motion_radii", v, e, note=note, unit="radius", converged=ok, converged_note=cwhy,
            error_kind=block.format("diffusion exit_abs_dx_err"))
    else:
        add("lateral_motion_radii", None, note="not measured: run with --estimators ...,diffusion")

    tracked = finite_or_none(res.run.get("collisions"))
    discarded = finite_or_none(res.run.get("transient_collisions"))
    grains = res.grains()
    add("collisions_discarded", discarded, note="from the results file's /run", exact=True)
    add("collisions_tracked", tracked, note="from the results file's /run", exact=True)
    add("collisions_per_grain", tracked / grains if tracked and grains else None, note="tracked / grains", exact=True)
    escapes = finite_or_none((summary or {}).get("sieve_escapes"))
    if escapes is not None and grains:
        add("passes_through_system", escapes / grains, note="sieve escapes of the measured part / grains (run summary)",
            exact=True)
    else:
        add("passes_through_system", None, note="not measured: pass --summary RUN.json (granular run --summary)",
            exact=True)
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


def write_page(out, res, compare, table, figures, fit, quick=False):
    e = html.escape
    quick_banner = ("\n<p class=und>Quick run: short statistics, for the layout only; the paper's numbers need "
                    "tools/reproduce.sh without --quick.</p>") if quick else ""
    rows = []
    for r in table:
        ours = fmt(r["value"])
        if r["error"] is not None:
            ours += f" ± {fmt(r['error'])}"
        if r["low"] is not None and r["high"] is not None:
            ours += f" [{fmt(r['low'])}, {fmt(r['high'])}]"
        paper = fmt(r["paper"]) + (f" ± {fmt(r['paper_error'])}" if r.get("paper_error") is not None else "")
        ag = {"yes": "yes", "no": "<b>no</b>", "undetermined": "<span class=und>undetermined</span>",
              "not measured": "—", "no rule": "—"}[r["verdict"]]
        if r["agrees_note"] and r["verdict"] == "undetermined":
            ag += f"<br><small>{e(r['agrees_note'])}</small>"
        conv = ("—" if r["value"] is None else "exact" if r["error_kind"].startswith("exact")
                else "yes" if r["converged"] else f"<span class=und>no</span><br><small>{e(r['converged_note'])}</small>")
        rows.append(f"<tr><td>{e(r['name'])}</td><td>{e(r['description'])}</td><td>{e(paper)}</td>"
                    f"<td>{e(ours)}<br><small>{e(r['error_kind'])}</small></td><td>{conv}</td><td>{ag}</td>"
                    f"<td>{e(r['rule'])}<br><small>{e(r['note'])}</small></td></tr>")
    figs = []
    for f in figures:
        warn = "" if f["measured"] else ("<p class=miss>not measured: " + e("; ".join(f["missing"])) + "</p>")
        if f.get("notes"):
            warn += "<p class=und>" + e("; ".join(f["notes"])) + "</p>"
        figs.append(f"<figure><img src=\"{e(f['file'])}\" alt=\"{e(f['title'])}\"><figcaption><b>{e(f['title'])}.</b> "
                    f"{e(f['caption'])}{warn}</figcaption></figure>")
    run = ", ".join(f"{k} = {as_text(v)}" for k, v in sorted(res.run.items()))
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>granular report: {e(res.scene.get('name', ''))}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 6px;vertical-align:top;font-size:90%}} figure{{display:inline-block;
width:48%;vertical-align:top;margin:4px}} img{{max-width:100%}} .miss{{color:firebrick}}
.und{{color:darkorange;font-weight:bold}}</style></head><body>
<h1>Denniston &amp; Li (1999), reproduced</h1>
<p>Results: <code>{e(res.path)}</code> (scene “{e(str(res.scene.get('name', '')))}”, W = {res.width():g}){
    '' if compare is None else f"; W = {compare.width():g} for Fig. 2a: <code>{e(compare.path)}</code>"}.<br>
<small>Run: {e(run)}</small></p>
<p>Units: length in mean grain radii, mass in grain masses, time in √(radius/|g|) at |g| = 1 (the scene's units).
Error bars and bands are ±1 standard error from block averaging over time windows; intervals are 90%.
Each row says which error and interval it shows (under “ours”): that interval decides “agrees”. A row whose
error is missing, NaN or not converged is “undetermined”, never yes or no; so is one whose interval straddles the
rule's limit. Points without an error bar are drawn hollow, and a figure says on itself when its errors did not
converge or it comes from a quick run.</p>{quick_banner}
<h2>Numbers</h2>
<table><tr><th>quantity</th><th>what</th><th>paper</th><th>ours</th><th>converged</th><th>agrees</th><th>rule / notes</th></tr>
{''.join(rows)}</table>
<p>Also in <a href="table.json">table.json</a>. Fits: {e(fit.get('source', ''))}.</p>
<h2>Figures</h2>
{''.join(figs)}
</body></html>
"""
    replace_file(os.path.join(out, "index.html"), page)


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
    ap.add_argument("--curves", default=None,
                    help="the paper's stated curves (default: denniston-li-1999-curves.toml beside --reference)")
    ap.add_argument("--height", type=float, default=None, help="profile height (default: the reference's)")
    ap.add_argument("--quick", action="store_true", help="the results come from a quick run: say so on every figure")
    a = ap.parse_args(argv)
    if a.curves is None:
        a.curves = os.path.join(os.path.dirname(os.path.abspath(a.reference)), "denniston-li-1999-curves.toml")
    try:
        try:
            with open(a.reference, "rb") as fh:
                ref = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ReportError(f"{a.reference}: cannot read the reference values ({exc})")
        global PAPER_ALPHA
        if isinstance(ref.get("alpha"), dict) and "value" in ref["alpha"]:
            PAPER_ALPHA = (float(ref["alpha"]["value"]), float(ref["alpha"].get("error", 0.0)))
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
        figs = Figures(a.out, quick=a.quick)
        fig_snapshot(figs, res, a.checkpoint)
        fig_profiles(figs, res, height)
        fig_correlation(figs, res, compare)
        fig_power_law(figs, res, fit, "tau")
        fig_power_law(figs, res, fit, "path")
        fig_diffusion(figs, res)
        fig_stress(figs, res, height)
        fig_heat(figs, res, height, fit)
        curves = []
        try:
            with open(a.curves, "rb") as fh:
                curves = tomllib.load(fh).get("curve", [])
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ReportError(f"{a.curves}: cannot read the paper's curves ({exc})")
        fig_paper(figs, res, fit, height, curves, a.curves)
        table = build_table(res, ref, fit, summary, height)
        replace_file(os.path.join(a.out, "table.json"), json.dumps(table, indent=1, allow_nan=False))
        replace_file(os.path.join(a.out, "figures.json"), json.dumps(figs.items, indent=1))
        write_page(a.out, res, compare, table, figs.items, fit, a.quick)
    except ReportError as exc:
        print(f"granular report: {exc}", file=sys.stderr)
        return 1
    n_missing = sum(1 for f in figs.items if not f["measured"])
    count = lambda v: sum(1 for r in table if r["verdict"] == v)
    n_unconv = sum(1 for f in figs.items if f["measured"] and not f["converged"])
    print(f"report: {len(figs.items)} figures ({n_missing} with missing data, {n_unconv} with errors not converged "
          f"or missing), {len(table)} table entries ({count('yes')} agree, {count('no')} do not, "
          f"{count('undetermined')} undetermined) in {a.out}/index.html")
    return 0


if __name__ == "__main__":
    sys.exit(main())
