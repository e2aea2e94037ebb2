#!/usr/bin/env python3
"""granular sweep — an observable against a swept scene key, with error bars.

    sweep.py DIR/table.json --x KEY --y OBSERVABLE --out sweep.png

One series per combination of the other swept keys. Error bars: the merged
block-averaging error; the replicas' standard error is drawn as a wider,
lighter bar behind it (two independent estimates: docs/scaling.md).
Unconverged errors are drawn with open markers.
"""
import argparse
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def number(text):
    try:
        return float(text)
    except ValueError:
        return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("table")
    ap.add_argument("--x", required=True)
    ap.add_argument("--y", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rows = json.load(open(a.table))
    series = {}
    unit = ""
    for r in rows:
        keys = r.get("keys", {})
        if a.x not in keys:
            sys.exit(f"sweep.py: {a.table}: no swept key {a.x}")
        x = number(keys[a.x])
        if x is None:
            sys.exit(f"sweep.py: {a.table}: key {a.x} = {keys[a.x]} is not a number")
        for ob in r.get("observables", []):
            if ob.get("name") != a.y or ob.get("value") is None:
                continue
            unit = ob.get("unit", "") or unit
            other = ", ".join(f"{k} = {v}" for k, v in sorted(keys.items()) if k != a.x)
            series.setdefault(other, []).append(
                (x, ob["value"], ob.get("error"), ob.get("replica_error"), ob.get("converged", False)))
    if not series:
        sys.exit(f"sweep.py: {a.table}: no point has a value of {a.y}")
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for k, (label, pts) in enumerate(sorted(series.items())):
        pts.sort()
        color = f"C{k % 10}"
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        rep = [p[3] if p[3] is not None else 0.0 for p in pts]
        blk = [p[2] if p[2] is not None else 0.0 for p in pts]
        ax.errorbar(xs, ys, yerr=rep, fmt="none", ecolor=color, alpha=0.35, elinewidth=6, capsize=0)
        ax.errorbar(xs, ys, yerr=blk, fmt="-", color=color, capsize=3, label=label or None)
        for p in pts:
            ax.plot(p[0], p[1], "o", color=color, mfc=color if p[4] else "white")
    ax.set_xlabel(a.x)
    ax.set_ylabel(a.y + (f" [{unit}]" if unit else ""))
    if any(series.keys()):
        ax.legend(fontsize=8)
    fig.text(0.01, 0.01,
             "Bars: block-averaging error (thin) and between-replica standard error (wide, light); "
             "open markers: error not converged.", fontsize=7, wrap=True)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(a.out, dpi=120)


if __name__ == "__main__":
    main()
