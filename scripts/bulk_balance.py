#!/usr/bin/env python3
"""The momentum balance of a chute flow in the bulk, from chute-cg's profiles.csv.

In steady uniform flow sigma_xy / sigma_yy = -tan(theta) at every height (stress positive
in compression, gravity g (sin theta, -cos theta, 0)). This prints, for each kernel width w,
the mean and the range of |sigma_xy / sigma_yy| over the bulk, and tan(theta) beside it.

The bulk: the grid points where the solid fraction is above half its peak (the flowing
layer, without the dilute top), less the lowest and the highest quarter of that range (the
base layer and the free surface).

    python3 scripts/bulk_balance.py PROFILES_DIR [--json]

Reads PROFILES_DIR/profiles.csv and PROFILES_DIR/metadata.json (for theta). Standard
library only.
"""

import csv
import json
import math
import sys
from pathlib import Path


def column(header, name):
    """Index of the column whose name (before its unit) is `name`."""
    for k, h in enumerate(header):
        if h.split(" ")[0] == name:
            return k
    raise SystemExit(f"profiles.csv has no column {name!r}")


def bulk_rows(rows, phi):
    """Rows of one width that lie in the bulk (see the module doc)."""
    peak = max(r[phi] for r in rows)
    dense = [r for r in rows if r[phi] > 0.5 * peak]
    lo, hi = dense[0]["y"], dense[-1]["y"]
    return [r for r in dense if lo + 0.25 * (hi - lo) <= r["y"] <= lo + 0.75 * (hi - lo)]


def balance(folder):
    """{w: (mean, min, max, points)} of |sigma_xy/sigma_yy| in the bulk, and tan(theta)."""
    folder = Path(folder)
    meta = json.loads((folder / "metadata.json").read_text())
    theta = meta["inclination_deg"]
    with open(folder / "profiles.csv", newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        idx = {n: column(header, n) for n in ("w", "y", "solid_fraction", "sigma_xy", "sigma_yy")}
        by_width = {}
        for line in reader:
            if not line[idx["sigma_yy"]] or not line[idx["sigma_xy"]]:
                continue
            row = {n: float(line[k]) for n, k in idx.items()}
            by_width.setdefault(row["w"], []).append(row)
    out = {}
    for w, rows in sorted(by_width.items()):
        rows.sort(key=lambda r: r["y"])
        bulk = [r for r in bulk_rows(rows, "solid_fraction") if r["sigma_yy"] > 0]
        ratios = [abs(r["sigma_xy"] / r["sigma_yy"]) for r in bulk]
        if ratios:
            out[w] = (sum(ratios) / len(ratios), min(ratios), max(ratios), len(ratios))
    return out, math.tan(math.radians(theta)), theta


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) != 1:
        raise SystemExit(__doc__)
    result, tan, theta = balance(args[0])
    if "--json" in sys.argv:
        print(json.dumps({"theta_deg": theta, "tan_theta": tan,
                          "bulk": {str(w): dict(zip(("mean", "min", "max", "points"), v))
                                   for w, v in result.items()}}))
        return
    for w, (mean, lo, hi, n) in result.items():
        print(f"w = {w:g}: bulk |sigma_xy/sigma_yy| = {mean:.4f} (range {lo:.4f}..{hi:.4f} over "
              f"{n} points), tan theta = {tan:.4f} ({100 * (mean / tan - 1):+.2f} %)")


if __name__ == "__main__":
    main()
