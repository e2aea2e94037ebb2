#!/usr/bin/python3
"""granular tradeoff's figure: for every knob, the deviation of each observable
from the knob's reference value (in units of the combined error) against the
simulated time per CPU second. Plotting only: every number comes from
tradeoff.json, written by `granular tradeoff` (docs/tradeoffs.md).

    tradeoff.py tradeoff.json tradeoff.png
"""
import json
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(argv):
    if len(argv) != 3:
        print("usage: tradeoff.py TRADEOFF.json OUT.png", file=sys.stderr)
        return 2
    try:
        with open(argv[1]) as f:
            data = json.load(f)
    except (OSError, ValueError) as e:
        print(f"granular tradeoff: {argv[1]}: {e}", file=sys.stderr)
        return 1
    rows_ok = [r for r in data["rows"] if "error" not in r]  # a failed value has no numbers
    knobs = []
    for row in rows_ok:
        if row["knob"] not in knobs:
            knobs.append(row["knob"])
    n = max(len(knobs), 1)
    ncols = min(n, 4)
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.2 * nrows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, knob in zip(axes.flat, knobs):
        rows = [r for r in rows_ok if r["knob"] == knob]
        names = list(rows[0]["observables"].keys())
        for k, name in enumerate(names):
            xs, ys, hollow = [], [], []
            for r in rows:
                speed = r.get("engine_simulated_time_per_cpu_second") or r["simulated_time_per_cpu_second"]
                o = r["observables"][name]
                d = o["deviation_sigma"]
                if speed is None or d is None:
                    continue
                xs.append(speed)
                ys.append(d)
                hollow.append(not o["converged"])
            if not xs:
                continue
            line, = ax.plot(xs, ys, "-", lw=0.8, label=name)
            for x, y, h in zip(xs, ys, hollow):
                ax.plot([x], [y], "o", ms=5, color=line.get_color(),
                        markerfacecolor="none" if h else line.get_color())
        for r in rows:
            speed = r.get("engine_simulated_time_per_cpu_second") or r["simulated_time_per_cpu_second"]
            if speed is not None:
                ax.annotate(r["value"] + (" ★" if r["reference"] else ""), (speed, 0), textcoords="offset points",
                            xytext=(0, -14), ha="center", fontsize=7)
        ax.axhspan(-2, 2, color="0.9", zorder=0)
        ax.axhline(0, color="0.5", lw=0.6)
        scene_knob = rows[0].get("engine_simulated_time_per_cpu_second") is not None
        ax.set_xlabel("simulated time per CPU second" + (" (engine alone)" if scene_knob else " (with estimators)"))
        ax.set_ylabel("deviation from ★ [σ]")
        ax.set_title(knob)
        ax.legend(fontsize=7, loc="best")
    notes = []
    if data.get("quick"):
        notes.append("quick run: a smoke test, not a measurement")
    if any("error" in r for r in data["rows"]):
        notes.append("failed values left out: " + ", ".join(f"{r['knob']} = {r['value']}" for r in data["rows"] if "error" in r))
    if any(not o["converged"] for r in rows_ok for o in r["observables"].values()):
        notes.append("hollow: error not converged (run longer)")
    title = f"granular tradeoff: {data['scene']} ({data['time']} time units per run)"
    if notes:
        title += "\n" + "; ".join(notes)
    fig.suptitle(title, fontsize=9, color="firebrick" if data.get("quick") else "black")
    fig.tight_layout()
    try:
        fig.savefig(argv[2], dpi=110)
    except OSError as e:
        print(f"granular tradeoff: {argv[2]}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
