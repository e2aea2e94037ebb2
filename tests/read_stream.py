#!/usr/bin/python3
"""Reads a granular event stream with plain h5py and numpy (no code of ours),
as docs/format.md shows, and prints a few values as JSON for stream_test.

usage: read_stream.py STREAM.h5 OUT.json
"""
import json
import sys

import h5py
import numpy as np


def text(value):
    """String attributes are fixed-length ASCII: h5py returns bytes."""
    return value.decode() if isinstance(value, bytes) else str(value)


# Copied from docs/format.md (the test checks the documented code).
def positions_at(f, T):
    """Every grain's position and velocity at time T, from the full profile's
    columns: each grain's last event at or before T, extrapolated under gravity
    (chute and box scenes; wrap positions into the box for periodic ones)."""
    ev = f["events"]
    n = int(ev["committed"][0])
    m = int(np.searchsorted(ev["time"][:n], T, side="right"))   # rows with time <= T
    kind, out = ev["kind"][:m], ev["outcome"][:m]
    i, j, t = ev["i"][:m], ev["j"][:m], ev["time"][:m]
    r1, v1 = ev["r1"][:m], ev["v1_after"][:m]
    r2, v2 = ev["r2"][:m], ev["v2_after"][:m]
    r = f["initial/position"][:]
    v = f["initial/velocity"][:]
    t0 = np.full(len(r), f["initial"].attrs["time"])
    a = (kind != 2) | (out == 0)         # rows that set grain i (all but escapes)
    b = kind == 0                        # pairs set grain j too
    who = np.concatenate([i[a], j[b]])
    row = np.concatenate([np.flatnonzero(a), np.flatnonzero(b)])
    pos = np.concatenate([r1[a], r2[b]])
    vel = np.concatenate([v1[a], v2[b]])
    order = np.lexsort((row, who))       # by grain, then by row
    last = order[np.r_[who[order][1:] != who[order][:-1], True]]   # each grain's last row
    r[who[last]], v[who[last]], t0[who[last]] = pos[last], vel[last], t[row[last]]
    # Resting grains (format 1.3): a grain whose last rest row (kind 4) is a
    # sleep (outcome 1) stays put; until its wake it appears only as j of
    # hits on it, with velocity 0.
    rest = np.asarray(f["initial/asleep"][:], bool) if "asleep" in f["initial"] else np.zeros(len(r), bool)
    k4 = np.flatnonzero(kind == 4)
    if k4.size:
        o4 = np.lexsort((k4, i[k4]))
        last4 = k4[o4[np.r_[i[k4][o4][1:] != i[k4][o4][:-1], True]]]   # each grain's last rest row
        rest[i[last4]] = out[last4] == 1
    s = f["scene"].attrs
    g = np.array([s["gravity_x"], s["gravity_y"]])
    tau = np.where(rest, 0.0, T - t0)[:, None]
    return r + (v + 0.5 * g * tau) * tau, v + g * tau


def main(path, out):
    # swmr=True also opens a stream whose writer was killed or is still running.
    with h5py.File(path, "r", swmr=True) as f:
        creator = f["h5md/creator"].attrs
        module = f["h5md/modules/granular_events"].attrs
        events = f["events"]
        rows = int(events["committed"][0])  # rows flushed: read no further
        columns = text(events.attrs["columns"]).split(",")
        time = events["time"][:rows]
        kind = events["kind"][:rows]
        i = events["i"][:rows]
        j = events["j"][:rows]
        pairs = np.flatnonzero(kind == 0)
        first_pair = int(pairs[0])
        walls = np.flatnonzero(kind == 1)
        result = {
            "h5md_version": [int(v) for v in f["h5md"].attrs["version"]],
            "creator": text(creator["name"]) + " " + text(creator["version"]),
            "format_version": [int(v) for v in module["version"]],
            "complete": int(events.attrs["complete"]),
            "rows": rows,
            "columns": columns,
            "profile": text(events.attrs["profile"]),
            "precision": text(events.attrs["precision"]),
            "time_unit": text(events["time"].attrs["unit"]),
            "r1_unit": text(events["r1"].attrs["unit"]),
            "kind_counts": [int(c) for c in np.bincount(kind, minlength=4)],
            "sieve_escapes": int(np.count_nonzero((kind == 2) & (events["outcome"][:rows] == 1))),
            "first_pair_row": first_pair,
            "first_pair": {
                "time": float(time[first_pair]),
                "i": int(i[first_pair]),
                "j": int(j[first_pair]),
                "r1": [float(x) for x in events["r1"][first_pair]],
                "v2_after": [float(x) for x in events["v2_after"][first_pair]],
                "q": [float(x) for x in events["q"][first_pair]],
                "energy_lost": float(events["energy_lost"][first_pair]),
            },
            "first_wall_row": int(walls[0]),
            "first_wall_id": int(events["wall"][walls[0]]),
            "first_wall_r2_is_nan": bool(np.isnan(events["r2"][walls[0]]).all()),
            "last_time": float(time[-1]),
            "time_non_decreasing": bool(np.all(np.diff(time) >= 0)),
            "energy_lost_sum": float(np.sum(events["energy_lost"][:rows][pairs])),
            "initial_time": float(f["initial"].attrs["time"]),
            "initial_position_7": [float(x) for x in f["initial/position"][7]],
            "initial_radius_7": float(f["initial/radius"][7]),
            "scene_mu": float(f["scene"].attrs["mu"]),
            "scene_text": text(f["scene"].attrs["text"]),
            "index_rows": [int(r) for r in f["index/row"][: int(events["committed"][1])]],
        }
        # The state at a time in the middle, as docs/format.md computes it.
        T = 0.5 * (float(f["initial"].attrs["time"]) + float(time[-1]))
        r, v = positions_at(f, T)
        result["state_time"] = T
        result["state_r"] = r.tolist()
        result["state_v"] = v.tolist()
    with open(out, "w") as handle:
        json.dump(result, handle)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
