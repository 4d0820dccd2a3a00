#!/usr/bin/env python3
"""Steady-flow statistics of a chute run of one species (spheres or rods): mean down-slope
velocity <v_x>, kinetic energy per particle and bulk solid fraction phi over a time window,
with errors from block averages, and the drift of <v_x> (least-squares slope) across the
window.

    python3 scripts/flow_stats.py RUN.mcap [RUN2.mcap ...] [--from T0] [--to T1] [--block B]
                                  [--series DT] [--fit-from TF]

With several runs (other seeds of one scene), it also prints the ensemble mean of each
quantity over the runs with its standard error from their scatter (std / sqrt(n)): the
error of a chaotic flow's time average that includes its slow wander, which block errors
of a single run miss.

Units are those of the run: with sphere diameter d = 1 and g = 1, velocities are in
sqrt(g d), energies in m g d (divided by the particle mass m here) and times in sqrt(d/g).
The particle volume is the species' (core cylinder and two caps).

Bulk phi: per particle frame, the middle half of the particles (centres between the 25 % and
75 % quantiles of height) fill the slab between those heights; phi = (N/2) V / (L_x L_z dy).
Away from the base and the free surface this is the solid fraction of the bulk.

With --fit-from, <v_x>(t) from TF on is fitted by v_inf - A exp(-t/T) (a flow relaxing to
a steady state; T on a grid, v_inf and A by least squares), to tell how far from steady a
run still is.

Errors: the window is cut into blocks of length B (default 20, several times the
correlation time of <v_x> and KE in these runs); the error of a mean is the standard
deviation of the block means over sqrt(blocks - 1).
"""

import argparse
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import read_trajectory  # noqa: E402


def block_mean(times, values, t0, t1, block):
    """Mean over [t0, t1) and its block-average error (NaN with fewer than 2 blocks)."""
    inside = (times >= t0) & (times < t1)
    edges = np.arange(t0, t1 + 1e-9, block)
    means = [values[(times >= a) & (times < b)].mean()
             for a, b in zip(edges[:-1], edges[1:]) if np.any((times >= a) & (times < b))]
    err = np.std(means) / np.sqrt(len(means) - 1) if len(means) > 1 else float("nan")
    return values[inside].mean(), err, len(means)


def relaxation_fit(times, values, t0):
    """(v_inf, T, rms) of the best fit v_inf - A exp(-t/T) to the values from t0 on."""
    t, v = times[times >= t0], values[times >= t0]
    best = None
    for T in np.geomspace(1.0, 1e4, 400):
        design = np.column_stack([np.ones_like(t), -np.exp(-(t - t0) / T)])
        coef, *_ = np.linalg.lstsq(design, v, rcond=None)
        rms = np.sqrt(np.mean((design @ coef - v) ** 2))
        if best is None or rms < best[2]:
            best = (coef[0], T, rms)
    return best


def correlation_time(times, values, t0, t1):
    """Integrated autocorrelation time of the values in [t0, t1) after removing a linear
    trend, summed up to the first zero crossing of the autocorrelation."""
    inside = (times >= t0) & (times < t1)
    t, v = times[inside], values[inside]
    if len(v) < 4:
        return float("nan")
    v = v - np.polyval(np.polyfit(t, v, 1), t)
    dt = np.median(np.diff(t))
    c = np.correlate(v, v, "full")[len(v) - 1:]
    c = c / c[0]
    end = np.argmax(c <= 0) if np.any(c <= 0) else len(c)
    return dt * (0.5 + c[1:end].sum())


def bulk_phi(frame, area, volume):
    y = frame[:, 1]
    lo, hi = np.quantile(y, [0.25, 0.75])
    return 0.5 * len(y) * volume / (area * (hi - lo))


def run_stats(path, a):
    """Prints the statistics of one run; returns {quantity: window mean}."""
    run = read_trajectory.read(path)
    h = run["header"]
    sp = h["species"][0]
    m, r = sp["mass"], sp["radius"]
    n = len(h["particle_species"])
    e = run["energy"]
    te = np.asarray(e["times"])
    ke = (np.asarray(e["translational"]) + np.asarray(e["rotational"])) / (n * m)
    vx = np.asarray(e["mean_velocity_x"])
    tp = np.asarray(run["times"])
    box = h["box_size"]
    volume = np.pi * r**2 * sp["core_length"] + 4.0 / 3.0 * np.pi * r**3
    phi = np.array([bulk_phi(f, box[0] * box[2], volume) for f in run["positions"]])
    t1 = a.t1 if a.t1 is not None else te[-1]
    t0 = a.t0 if a.t0 is not None else max(0.0, t1 - 100.0)
    print(f"{path}: theta = {h['inclination_deg']} deg, N = {n}, "
          f"energy samples to t = {te[-1]:.1f}, frames to t = {tp[-1]:.1f}")
    if a.series > 0:
        print("   t    <v_x>   KE/(m g d)   phi_bulk")
        for t in np.arange(0.0, te[-1] + 1e-9, a.series):
            i = np.argmin(abs(te - t))
            j = np.argmin(abs(tp - t))
            print(f"{te[i]:6.1f} {vx[i]:8.3f} {ke[i]:10.3f} {phi[j]:10.3f}")
    means = {}
    for name, times, values in [("<v_x>", te, vx), ("KE/(m g d)", te, ke), ("phi_bulk", tp, phi)]:
        mean, err, blocks = block_mean(times, values, t0, t1, a.block)
        tau = correlation_time(times, values, t0, t1)
        means[name] = mean
        print(f"{name:>11} over t = {t0:.0f}-{t1:.0f}: {mean:.4f} +- {err:.4f} "
              f"({blocks} blocks of {a.block}; correlation time {tau:.1f})")
    inside = (te >= t0) & (te < t1)
    slope = np.polyfit(te[inside], vx[inside], 1)[0]
    g_sin = np.linalg.norm(h["gravity"]) * np.sin(np.radians(h["inclination_deg"]))
    print(f"  d<v_x>/dt over the window: {slope:.4e} ({slope / g_sin:.2%} of g sin theta)")
    if a.tf is not None:
        v_inf, T, rms = relaxation_fit(te, vx, a.tf)
        print(f"  <v_x> from t = {a.tf:.0f}: v_inf - A exp(-t/T) with v_inf = {v_inf:.3f}, "
              f"T = {T:.1f} (rms {rms:.3f})")
    return means


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--from", dest="t0", type=float, default=None)
    ap.add_argument("--to", dest="t1", type=float, default=None)
    ap.add_argument("--block", type=float, default=20.0)
    ap.add_argument("--series", type=float, default=0.0, help="print the series every DT")
    ap.add_argument("--fit-from", dest="tf", type=float, default=None)
    a = ap.parse_args()
    runs = [run_stats(p, a) for p in a.paths]
    if len(runs) > 1:
        print(f"ensemble of {len(runs)} runs (mean +- std/sqrt(n) of the run means):")
        for name in runs[0]:
            x = np.array([r[name] for r in runs])
            print(f"{name:>11}: {x.mean():.4f} +- {x.std(ddof=1) / np.sqrt(len(x)):.4f} "
                  f"(runs: {', '.join(f'{v:.4f}' for v in x)})")


if __name__ == "__main__":
    main()
