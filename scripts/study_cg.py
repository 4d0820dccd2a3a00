"""The study's coarse-graining: chute-cg over a steady run's averaging window and its blocks,
bulk means of the profiles, and the layering of the solid fraction (used by scripts/study.py).

Every number is read from chute-cg's outputs; the arithmetic here is bookkeeping on them:
bulk means over the heights that hold the middle half of the flowing mass, spreads across
widths, block standard errors, and a least-squares fit of the period-d oscillation of φ(y).
"""

import csv
import functools
import hashlib
import json
import math
import os
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CG = Path(os.environ.get("CHUTE_CG", ROOT / "target" / "release" / "chute-cg"))
SIM = Path(os.environ.get("CHUTE_SIM", ROOT / "target" / "release" / "chute-sim"))

# The bulk columns every analysis keeps (σ^c beside σ^k, so that their orders of magnitude
# can be compared; the yy and zz components beside xx, as the paper discusses them).
COLUMNS = ("sigma_k_xx", "sigma_k_yy", "sigma_k_zz", "T_k_xx", "sigma_c_xx", "sigma_c_yy", "D_y",
           "V_x", "solid_fraction")
# T^k_direct (a second pass over the frames) is computed for the whole window only.
WHOLE_COLUMNS = COLUMNS + ("T_k_direct_xx",)
# The two choices the paper leaves open: how a rod's mass is spread, and what velocity the
# fluctuations are taken about (model.md §5). The study's default is the first of each.
MASS_MODELS = ("segment", "point")
VELOCITY_FIELDS = ("steady", "per-frame")


@dataclass(frozen=True)
class SceneFacts:
    """What the study needs of a scene, as `chute-sim plan --json` describes it: the
    scene's one parse is chute-sim's, never the study's own reading of the TOML."""

    count: int  # N_p
    length: float  # tip-to-tip l
    radius: float  # r
    total_mass: float
    cell: tuple  # (L_x, L_z)
    start: str  # "at rest" or the Bagnold start
    window: float  # the plateau test's window
    drift_tolerance: float

    @property
    def diameter(self) -> float:
        return 2 * self.radius

    def solid_depth(self) -> float:
        """The layer's solid depth in particle diameters: N_p V_p / (A d), its height at φ = 1."""
        r = self.radius
        volume = math.pi * r * r * (self.length - 2 * r) + 4 / 3 * math.pi * r ** 3
        return self.count * volume / (self.cell[0] * self.cell[1] * self.diameter)


_FACTS = {}


def scene_facts(scene: Path) -> SceneFacts:
    """The planned facts of `scene` (one `chute-sim plan` per scene and process)."""
    if scene not in _FACTS:
        proc = subprocess.run([str(SIM), "plan", str(scene), "--json"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"study: chute-sim plan {scene} failed:\n{proc.stderr}")
        text = "\n".join(json.loads(proc.stdout)["scene"])
        num = lambda pattern: float(re.search(pattern, text)[1])  # noqa: E731
        box = re.search(r"box: ([\d.]+) × ([\d.]+) × ([\d.]+)", text).groups()
        _FACTS[scene] = SceneFacts(int(num(r"N_p = (\d+)")), num(r" l = ([\d.e+-]+)"), num(r" r = ([\d.e+-]+)"),
                                   num(r"total mass ([\d.e+-]+)"), (float(box[0]), float(box[2])),
                                   re.search(r"start: ([^;]*);", text)[1], num(r"regime windows of ([\d.]+)"),
                                   num(r"drift tolerance ([\d.]+)"))
    return _FACTS[scene]


def zeta_name(zeta: float) -> str:
    """ζ as the scene files spell it: 1.01, 1.5, 2.0."""
    return f"{zeta:.1f}" if round(zeta, 1) == zeta else f"{zeta:g}"


def cg_profile(files, out: Path, widths, mass: str = "segment", kinetic: str = "steady",
               window=None, plots: bool = True, direct: bool = True) -> dict:
    """chute-cg profile into `out` (skipped when its metadata exists); returns the metadata.
    `window` (t0, t1) overrides the recorded steady window (the replicas' common stretch, or
    a block of it); `direct` adds the second pass of T^k_direct."""
    meta = out / "metadata.json"
    if not meta.exists():
        cmd = [str(CG), "profile", *map(str, files), "-o", str(out), "--quiet",
               "--w", ",".join(f"{w:.6g}" for w in widths), "--mass", mass, "--kinetic", kinetic]
        if window:
            cmd += ["--t-min", repr(window[0]), "--t-max", repr(window[1])]
        if not direct:
            cmd.append("--no-direct")
        if not plots:
            cmd.append("--no-plots")
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"study: chute-cg failed on {files[0]}:\n{proc.stderr}")
    return json.loads(meta.read_text())


def read_profiles(out: Path) -> dict:
    """profiles.csv as {w: {column: [values]}} (empty cells are None)."""
    by_w = {}
    with (out / "profiles.csv").open() as f:
        reader = csv.reader(f)
        header = [h.split(" ")[0] for h in next(reader)]
        for cells in reader:
            w = float(cells[0])
            cols = by_w.setdefault(w, {h: [] for h in header})
            for h, c in zip(header, cells):
                cols[h].append(float(c) if c else None)
    return by_w


def bulk_range(profiles: dict) -> tuple:
    """Heights holding the middle half of the flowing mass (the smallest width's ρ)."""
    cols = profiles[min(profiles)]
    y, rho = cols["y"], [r or 0.0 for r in cols["rho"]]
    total = sum(rho)
    acc, lo, hi = 0.0, None, None
    for yi, ri in zip(y, rho):
        acc += ri
        if lo is None and acc >= 0.25 * total:
            lo = yi
        if hi is None and acc >= 0.75 * total:
            hi = yi
    return lo, hi


def bulk_mean(cols: dict, column: str, lo: float, hi: float) -> float:
    vals = [v for y, v in zip(cols["y"], cols[column]) if lo <= y <= hi and v is not None]
    return sum(vals) / len(vals)


def steady_window(meta: dict) -> tuple:
    """The averaging window chute-cg used: the steady window of the run's last part."""
    for entry in reversed(meta["inputs"]):
        if entry.get("steady_window"):
            return tuple(float(t) for t in entry["steady_window"])
    raise SystemExit(f"study: {meta['inputs'][0]['path']} recorded no steady window")


def relative_spread(values: list) -> float:
    """(max − min) / mean of the values."""
    return (max(values) - min(values)) / (sum(values) / len(values))


def std_error(values: list) -> float:
    n = len(values)
    mean = sum(values) / n
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n)


@dataclass
class KineticAnalysis:
    """Bulk kinetic and contact stresses against w for one steady run and one choice of mass
    model and velocity field, over the whole steady window and over its blocks."""

    widths: list
    bulk: tuple
    window: tuple
    frames: int
    whole: dict  # column → bulk mean per width
    blocks: list  # per block: column → bulk mean per width
    kernel_moment: list  # D_y of a point mass in a uniform region (the kernel's moment) per width
    out: Path  # the chute-cg folder of the whole window

    def spread(self, column: str, upto: int) -> tuple:
        """Relative spread over widths [0, upto] and its standard error from the blocks (the
        spread of each block: the widths share the particles, so this error is small)."""
        value = relative_spread(self.whole[column][: upto + 1])
        per_block = [relative_spread(b[column][: upto + 1]) for b in self.blocks]
        return value, std_error(per_block)

    def value_error(self, column: str, upto: int) -> float:
        """The largest relative standard error, over widths [0, upto], of the bulk value itself
        from its block means: the statistical error of the quantity that is compared."""
        return max(self.error(column, i) / abs(self.whole[column][i]) for i in range(upto + 1))

    def smoothed_spread(self, column: str, upto: int) -> float:
        """Relative spread over widths [0, upto] of the bulk means of the finest width's
        profile smoothed by a Gaussian to each width (its variance the difference of the
        kernels' second moments): what averaging the profile's curvature over the kernel
        alone makes of the spread, without any change of the stress's definition."""
        import numpy as np

        prof = read_profiles(self.out)
        fine = prof[self.widths[0]]
        y = np.asarray(fine["y"])
        values = np.asarray([np.nan if v is None else v for v in fine[column]])
        known = ~np.isnan(values)
        bulk = (y >= self.bulk[0]) & (y <= self.bulk[1])
        means = []
        for moment in self.kernel_moment[: upto + 1]:
            variance = moment - self.kernel_moment[0]
            if variance <= 0.0:
                means.append(float(values[bulk & known].mean()))
                continue
            weight = np.exp(-0.5 * (y[:, None] - y[None, :]) ** 2 / variance) * known[None, :]
            smoothed = weight @ np.where(known, values, 0.0) / weight.sum(axis=1)
            means.append(float(smoothed[bulk].mean()))
        return relative_spread(means)

    def error(self, column: str, i: int) -> float:
        """Standard error of the bulk value at width i from the block means."""
        return std_error([b[column][i] for b in self.blocks])

    def excess(self, over: str, under: str, i: int) -> tuple:
        """(whole[over]/whole[under] − 1) at width i and its standard error over the blocks."""
        ratios = [b[over][i] / b[under][i] - 1.0 for b in self.blocks]
        return self.whole[over][i] / self.whole[under][i] - 1.0, std_error(ratios)


def kinetic_analysis(files, out: Path, widths, blocks: int, mass: str = "segment",
                     kinetic: str = "steady", window=None) -> KineticAnalysis:
    """chute-cg over the steady window (`window`, or the one the run recorded) and over
    `blocks` equal sub-windows of it, with one mass model and velocity field; bulk means
    over the middle half of the layer's mass. Several files (replicas) average together."""
    folder = out / f"{mass}-{kinetic}"
    meta = cg_profile(files, folder, widths, mass, kinetic, window,
                      plots=(mass, kinetic) == ("segment", "steady"))
    prof = read_profiles(folder)
    lo, hi = bulk_range(prof)
    ws = sorted(prof)

    def bulk(p, columns=COLUMNS):
        return {c: [bulk_mean(p[w], c, lo, hi) for w in ws] for c in columns}

    t0, t1 = window if window else steady_window(meta)
    per_block = []
    for b in range(blocks):
        win = (t0 + (t1 - t0) * b / blocks, t0 + (t1 - t0) * (b + 1) / blocks)
        block = out / f"{mass}-{kinetic}-block-{b}"
        cg_profile(files, block, widths, mass, kinetic, win, plots=False, direct=False)
        per_block.append(bulk(read_profiles(block)))
    moments = [m for _, m in sorted(meta["kernel_second_moments"])]
    return KineticAnalysis(ws, (lo, hi), (t0, t1), meta["frames"], bulk(prof, WHOLE_COLUMNS), per_block, moments, folder)


def analyses_of(files, out: Path, widths, blocks: int, window=None) -> dict:
    """Every (mass model, velocity field) pair of one steady run: {(mass, kinetic): analysis}."""
    return {(m, k): kinetic_analysis(files, out, widths, blocks, m, k, window)
            for m in MASS_MODELS for k in VELOCITY_FIELDS}


# ------------------------------------------------------------------------------------------
# Replicas: a flowing angle's seeds judged together by chute-sim (model.md §7)


@functools.cache
def judge_identity() -> str:
    """The SHA-256 of the chute-sim that judges: a verdict kept from another build (whose
    rules may differ) is not reused."""
    return hashlib.sha256(SIM.read_bytes()).hexdigest()


def judge_replicas(files, cache: Path, rows: list) -> dict:
    """`chute-sim judge --json` of the replicas `files` (kept in `cache`, and judged again
    when the files or the judging chute-sim change); returns {"judge": its JSON, "stretch":
    [t0, t1] or None, "row": the row of the replicas judged together, in the columns of the
    sweep rows `rows` of the map run (first) and of every replica run}."""
    # Every part of each run: a run continued since is judged again.
    key = [[str(part), part.stat().st_size] for f in files for part in sorted(f.parent.glob(f"{f.stem}*.mcap"))]
    if cache.exists():
        kept = json.loads(cache.read_text())
        if kept.get("files") == key and kept.get("judged_by") == judge_identity():
            return replica_result(kept["judge"], rows)
    proc = subprocess.run([str(SIM), "judge", "--json", *map(str, files)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"study: chute-sim judge failed on {', '.join(map(str, files))}:\n{proc.stderr}")
    judged = json.loads(proc.stdout)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"files": key, "judged_by": judge_identity(), "judge": judged}, indent=1))
    return replica_result(judged, rows)


def text(x) -> str:
    """A value as a sweep.csv cell: empty for None."""
    return "" if x is None else repr(float(x))


@dataclass
class SeedHistory:
    """One seed of a steady set: its ⟨v_x⟩ in block means over its whole run, and over the
    common stretch the change of ⟨v_x⟩ and KE from the first third to the last (relative to
    the stretch's mean), with its drift per window and own error from the judge."""

    seed: int
    times: list
    velocity: list
    velocity_change: float
    energy_change: float
    drift: dict
    energy_drift: dict


def run_energy(first: Path) -> tuple:
    """(times, ⟨v_x⟩, KE) of the whole run whose first part is `first`: each part up to half
    an energy interval before the next part's first sample (a part's tail past the
    checkpoint the next resumed from, with the extra sample at its own last step, is not
    the run's)."""
    import numpy as np
    import read_trajectory

    parts = [first] + sorted(first.parent.glob(f"{first.stem}.part*.mcap"),
                             key=lambda f: int(f.stem.rsplit(".part", 1)[1]))
    energies = [read_trajectory.read(f)["energy"] for f in parts]
    t, v, ke = [], [], []
    for k, e in enumerate(energies):
        times = np.asarray(e["times"])
        if k + 1 < len(energies):
            keep = times < energies[k + 1]["times"][0] - 0.5 * np.median(np.diff(times))
        else:
            keep = np.ones(len(times), bool)
        t.append(times[keep])
        v.append(np.asarray(e["mean_velocity_x"])[keep])
        ke.append((np.asarray(e["translational"]) + np.asarray(e["rotational"]))[keep])
    return np.concatenate(t), np.concatenate(v), np.concatenate(ke)


def plateau_history(judged: dict, block: float = 5.0) -> list:
    """The evidence that the seeds of a steady set (`chute-sim judge --json` output) have
    stopped changing: a [`SeedHistory`] per seed, read from its run's energy channel."""
    import numpy as np

    t0, t1 = judged["stretch"]
    out = []
    for m in judged["members"]:
        t, v, ke = run_energy(Path(m["file"]))
        edges = np.arange(0.0, t[-1] + block, block)
        mids, means = [], []
        for a, b in zip(edges[:-1], edges[1:]):
            inside = (t >= a) & (t < b)
            if inside.any():
                mids.append(0.5 * (a + b))
                means.append(float(v[inside].mean()))
        inside = (t >= t0) & (t <= t1)
        third = max(int(inside.sum()) // 3, 1)

        def change(x):
            x = x[inside]
            return float((x[-third:].mean() - x[:third].mean()) / x.mean())

        plateau = m["statistics"]["plateau"]
        out.append(SeedHistory(m["seed"], mids, means, change(v), change(ke),
                               plateau["velocity_drift"], plateau["kinetic_energy_drift"]))
    return out


def replica_result(judged: dict, rows: list) -> dict:
    st, stretch = judged.get("statistics"), judged.get("stretch")
    plateau = (st or {}).get("plateau") or {}

    def est(e, key):
        return {key: text(e["value"]) if e else "", f"{key}_err": text(e["error"]) if e else ""}

    steady = judged["regime"] == "Steady"
    row = {
        "verdict": judged["regime"].lower(),
        "single_verdict": rows[0]["verdict"],
        "replicas": str(len(judged["members"])),
        "detail": judged["detail"],
        "steady_start": text(stretch[0]) if steady else "",
        "average_from": text(stretch[0]) if steady else "",
        "average_to": text(stretch[1]) if steady else "",
        "transient_end": text(stretch[0]) if stretch else "",
        **est(st and st["mean_velocity_x"], "vx"),
        **est(judged.get("velocity_over_sqrt_gd"), "vx_over_sqrt_gd"),
        **est(judged.get("solid_fraction"), "phi"),
        **est(judged.get("flow_height"), "h"),
        **est(plateau.get("velocity_drift"), "vx_drift"),
        **est(plateau.get("kinetic_energy_drift"), "ke_drift"),
        "end_time": text(stretch[1] if stretch else min(float(r["end_time"]) for r in rows)),
        "wall_s": text(sum(float(r["wall_s"] or 0) for r in rows)),
    }
    # Seeds that came to rest each stop there, so their common stretch ends with the
    # earliest and its mean is still decelerating: a set whose every run arrested is
    # arrested (a bed at rest on the incline stays at rest).
    arrested = sum(r["verdict"] == "arrested" for r in rows)
    row["arrested_seeds"] = str(arrested)
    if arrested == len(rows):
        row["verdict"] = "arrested"
        row["detail"] = "every seed came to rest, by t = " + f"{max(float(r['end_time']) for r in rows):.1f}"
    return {"judge": judged, "stretch": stretch, "row": row}


def member_rows(judged: dict) -> dict:
    """{seed: row} of each replica over the common stretch: its own verdict there, ⟨v_x⟩ /
    √(g d) and bulk φ (the scale from the pooled values)."""
    j = judged["judge"]
    pooled_v, scaled_v = j["statistics"]["mean_velocity_x"], j.get("velocity_over_sqrt_gd")
    scale = scaled_v["value"] / pooled_v["value"] if scaled_v and pooled_v["value"] else None
    out = {}
    for m in j["members"]:
        st, bulk = m.get("statistics") or {}, m.get("bulk") or {}
        v = st.get("mean_velocity_x")
        out[m["seed"]] = {
            "verdict": (m.get("regime") or "undetermined").lower(),
            "vx_over_sqrt_gd": text(v["value"] * scale) if v and scale else "",
            "phi": text(bulk["solid_fraction"]["value"]) if bulk else "",
        }
    return out


# ------------------------------------------------------------------------------------------
# Layering: the period-d oscillation of φ(y) in the bulk


# The amplitude from which a bulk counts as layered (see Layering.layered).
LAYERED = 0.10


@dataclass
class Layering:
    """The solid fraction's oscillation in the bulk at the smallest width: φ(y) fitted by
    φ̄ + a cos(2π y/λ) + b sin(2π y/λ) over the bulk, for the λ near d that fits best."""

    amplitude: float  # √(a² + b²) / φ̄
    period: float  # λ / d
    mean: float  # φ̄
    heights: int  # grid points fitted
    background: float  # the mean amplitude of the same fit at periods of 1.5–2.5 d

    @property
    def layered(self) -> bool:
        """An oscillation at the period of a layer of at least 10 % of φ̄ and three times the
        one at periods no layer has. Disordered dense flows give 2–7 % in the bulk at
        w = d/20 (rods and spheres alike), the ordered near-sphere flows of earlier maps
        about 25 %: the threshold sits between them."""
        return self.amplitude > max(LAYERED, 3 * self.background)


def fit_oscillation(y: list, phi: list, period: float) -> tuple:
    """Least-squares φ̄, a, b of φ̄ + a cos(k y) + b sin(k y), k = 2π/period, and the residual."""
    import numpy as np

    k = 2 * math.pi / period
    design = np.column_stack([np.ones(len(y)), np.cos(k * np.asarray(y)), np.sin(k * np.asarray(y))])
    coef, *_ = np.linalg.lstsq(design, np.asarray(phi), rcond=None)
    residual = float(np.sum((design @ coef - np.asarray(phi)) ** 2))
    return float(coef[0]), float(coef[1]), float(coef[2]), residual


def layering(profiles: dict, d: float) -> Layering | None:
    """The bulk's layering at the smallest width of `profiles` (None without a bulk).

    The period is searched over 0.8–1.2 d (layers of rods lying in the flow plane are a little
    thinner than d, of tilted rods a little thicker): the one whose fit leaves the smallest
    residual. Its background is the same fit at periods no layer has, where only the noise
    of the profile and the layer's slow variation with height remain."""
    w = min(profiles)
    lo, hi = bulk_range(profiles)
    cols = profiles[w]
    pts = [(y, p) for y, p in zip(cols["y"], cols["solid_fraction"]) if lo <= y <= hi and p is not None]
    if len(pts) < 8 or hi - lo < d:
        return None
    y, phi = [p[0] for p in pts], [p[1] for p in pts]
    best = None
    for k in range(41):
        period = d * (0.8 + 0.01 * k)
        mean, a, b, res = fit_oscillation(y, phi, period)
        if best is None or res < best[-1]:
            best = (period, mean, a, b, res)
    period, mean, a, b, _ = best
    off = [fit_oscillation(y, phi, d * (1.5 + 0.05 * k)) for k in range(21)]
    background = sum(math.hypot(f[1], f[2]) / f[0] for f in off) / len(off)
    return Layering(math.hypot(a, b) / mean, period / d, mean, len(pts), background)
