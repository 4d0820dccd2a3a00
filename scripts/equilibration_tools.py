#!/usr/bin/env python3
"""Truncation points of time series by the standard tools of molecular simulation.

    python3 scripts/equilibration_tools.py SERIES.json

SERIES.json holds {"name": [x0, x1, ...], ...}. Prints one JSON object, per series the
index of the end of the initial transient by
  - pymbar's timeseries.detect_equilibration (Chodera 2016: maximum effective sample size;
    "pymbar"), and
  - red-molsim's detect_equilibration_window with method "min_sse" (Clark, Cole and Michel
    2024: the minimum squared standard error with a windowed variance, MSER's
    generalisation to correlated data; "red_min_sse"),
with the statistical inefficiency g that pymbar found at its truncation point ("pymbar_g").
chute's own rule (MSER-5, chute-regime's transient module) is compared with these in
formats/regime/tests/standard_tools.rs.
"""
import json
import sys
import warnings

import numpy as np

warnings.filterwarnings("ignore")


def main():
    with open(sys.argv[1]) as f:
        series = json.load(f)
    # pymbar prints a banner about JAX on import; keep stdout for the JSON.
    stdout = sys.stdout
    sys.stdout = sys.stderr
    from pymbar import timeseries
    import red
    out = {}
    for name, x in series.items():
        x = np.asarray(x, dtype=float)
        t0, g, _neff = timeseries.detect_equilibration(x, fast=False, nskip=max(1, len(x) // 400))
        idx, _g, _ess = red.detect_equilibration_window(x, method="min_sse", plot=False)
        out[name] = {"pymbar": int(t0), "pymbar_g": float(g), "red_min_sse": int(idx)}
    sys.stdout = stdout
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
