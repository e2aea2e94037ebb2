"""Rewrites a results file in the encoding of results format 1.1 (what granular
wrote before format 2.0): every /run attribute and estimator option a string,
the options attribute a JSON object of strings, no /h5md group, no dims or
components. tests/results_format_test.cpp runs the readers on the result.

usage: downgrade_results.py FILE
"""
import json
import sys

import h5py
import numpy as np


def text(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return ",".join(text(x) for x in v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return "%.17g" % float(v)       # the old writers' format_number
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return str(v)


def main(path):
    with h5py.File(path, "r+") as f:
        f.attrs["format_version_major"] = np.uint64(1)
        f.attrs["format_version_minor"] = np.uint64(1)
        for k, v in list(f["run"].attrs.items()):
            f["run"].attrs[k] = text(v)
        for g in f["estimators"].values():
            opts = {}
            for k, v in list(g.attrs.items()):
                if k.startswith("option."):
                    g.attrs[k] = text(v)
                    opts[k[len("option."):]] = text(v)
            g.attrs["options"] = json.dumps(opts, sort_keys=True, separators=(",", ":"))

            def strip(name, obj):
                if isinstance(obj, h5py.Dataset):
                    for a in ("dims", "components"):
                        if a in obj.attrs:
                            del obj.attrs[a]
            g.visititems(strip)
        del f["h5md"]


if __name__ == "__main__":
    main(sys.argv[1])
