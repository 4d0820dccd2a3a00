#!/usr/bin/env python3
"""The paper's study with chute: a regime map over inclination θ and aspect ratio ζ, and the
kinetic-stress figures (Fig. 2 and 3 analogs, the D inset, the structure) of steady flows.

Run through `scripts/study` (which builds the programs first). It drives `chute-sim sweep`
(one single-point sweep per map point, so that every point resumes on its own) and
`chute-cg profile`; every number it reports is read from their outputs. The only arithmetic
here is bookkeeping on those outputs: bulk means of profiles over the middle half of the
layer's mass, spreads across widths, and block errors from chute-cg run on sub-windows.

    scripts/study [--quick] [--jobs N] [--work DIR] [--docs DIR]
    scripts/study kinetic-spread RUN.mcap --zeta Z --w-over-d 0.05,1 [--blocks 4]

The full mode maps ζ = 1.01, 1.5, 2.0 and 3.0 (scenes/reduced) in 1° steps, refined to 0.5°
where the verdict changes, and writes docs/study.md with its plots under docs/study/; the
quick mode maps ζ = 1.01 and 1.5 in 4° steps and analyses one steady point of each, writing
its report into the work folder. A killed study continues where it stopped when the same
command is run again: finished points are kept, running points resume from their last
checkpoint, and the wall time of every part is summed in the report.
"""

import argparse
import csv
import json
import math
import os
import platform
import re
import resource
import signal
import subprocess
import sys
import threading
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The programs: the release build of this checkout, or CHUTE_SIM / CHUTE_CG (the tests).
SIM = Path(os.environ.get("CHUTE_SIM", ROOT / "target" / "release" / "chute-sim"))
CG = Path(os.environ.get("CHUTE_CG", ROOT / "target" / "release" / "chute-cg"))

# ------------------------------------------------------------------------------------------
# Configuration


@dataclass
class Mode:
    """What one mode of the study runs."""

    name: str
    zetas: list
    scene_dir: str
    # The map: angles start at `start[ζ]`, step outward by `search` until the layer arrests
    # below and accelerates above, then every `fill` degrees in between, then `refine`
    # between neighbours whose verdicts differ (None skips a stage).
    search: float
    fill: float | None
    refine: float | None
    max_duration: float
    backend: str
    # Kernel widths of the Fig. 2/3 analysis in units of the particle diameter d = l/ζ.
    w_over_d: list
    blocks: int
    finite_size: bool
    docs: Path | None
    work: Path


START_DEG = {1.01: 24.0, 1.3: 28.0, 1.5: 30.0, 2.0: 30.0, 2.5: 32.0, 3.0: 32.0}
LOWEST_DEG, HIGHEST_DEG = 10.0, 60.0
W_OVER_D = [0.05, 0.1, 0.25, 0.5, 1.0]


def make_mode(args) -> Mode:
    if args.quick:
        mode = Mode("quick", [1.01, 1.5], "scenes/reduced", 4.0, None, None, 50.0, "cpu",
                    W_OVER_D, 4, False, None, ROOT / "out" / "study-quick")
    elif args.gpu:
        mode = Mode("gpu", [1.01, 1.5, 2.0, 3.0], "scenes/table1", 2.0, 1.0, 0.5, 300.0,
                    "gpu", W_OVER_D, 5, True, ROOT / "docs", ROOT / "out" / "study-gpu")
    else:
        mode = Mode("full", [1.01, 1.5, 2.0, 3.0], "scenes/reduced", 2.0, 1.0, 0.5, 80.0,
                    "cpu", W_OVER_D, 4, True, ROOT / "docs", ROOT / "out" / "study")
    if args.work:
        mode.work = Path(args.work).resolve()
    if args.docs:
        mode.docs = Path(args.docs).resolve()
    if mode.docs is None:
        mode.docs = mode.work / "report"
    return mode


def zeta_name(zeta: float) -> str:
    """ζ as the scene files spell it: 1.01, 1.5, 2.0."""
    return f"{zeta:.1f}" if round(zeta, 1) == zeta else f"{zeta:g}"


def scene_file(mode: Mode, zeta: float) -> Path:
    return ROOT / mode.scene_dir / f"zeta-{zeta_name(zeta)}.toml"


def diameter(scene_path: Path) -> float:
    """d = l/ζ of the scene's rods (model.md §1: ζ = l/(2r))."""
    scene = tomllib.loads(scene_path.read_text())
    return scene["particles"]["length"] / scene["particles"]["zeta"]


# ------------------------------------------------------------------------------------------
# Points: one single-point `chute-sim sweep` each


@dataclass(frozen=True)
class Point:
    """One run of the study: a scene at an angle, as a variant of the map."""

    zeta: float
    theta: float
    variant: str = "map"  # "map", "wide" (cell 1.5× wider), "seed-2"

    @property
    def name(self) -> str:
        return f"zeta-{zeta_name(self.zeta)}_theta-{self.theta:.1f}_{self.variant}"


def widened_scene(source: Path, target: Path, factor: float = 1.5):
    """The scene with its cell `factor` wider in x and z and as many more particles (the same
    mass per base area); the base is scaled by the engine with the area."""
    text = source.read_text()
    size = re.search(r"^size_in_lengths = \[([^\]]*)\]", text, re.M)
    count = re.search(r"^count = (\d+)", text, re.M)
    if not size or not count:
        raise SystemExit(f"study: {source} has no box.size_in_lengths or particles.count to widen")
    lx, ly, lz = (float(v) for v in size.group(1).split(","))
    n = round(int(count.group(1)) * factor * factor)
    text = text.replace(size.group(0), f"size_in_lengths = [{lx * factor}, {ly}, {lz * factor}]")
    text = text.replace(count.group(0), f"count = {n}")
    text = "# written by scripts/study: " + f"{source.name}, cell {factor}x wider\n" + text
    target.write_text(text)


def point_sweep(mode: Mode, point: Point) -> Path:
    """Writes the point's sweep file (unchanged when it exists) and returns its path."""
    folder = mode.work / "points"
    folder.mkdir(parents=True, exist_ok=True)
    scene = scene_file(mode, point.zeta)
    if point.variant == "wide":
        wide = folder / f"zeta-{zeta_name(point.zeta)}-wide.toml"
        widened_scene(scene, wide)
        scene = wide
    seed = 2 if point.variant == "seed-2" else 1
    text = (
        f"# {point.name}: written by scripts/study ({mode.name} mode)\n"
        f'scene = "{scene}"\n\n[axes]\ninclination_deg = [{point.theta:.1f}]\nseeds = [{seed}]\n\n'
        f'[run]\nuntil = "steady"\nmax_duration = {mode.max_duration}\nbackend = "{mode.backend}"\n'
    )
    path = folder / f"{point.name}.toml"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def read_row(folder: Path) -> dict | None:
    table = folder / "sweep.csv"
    if not table.exists():
        return None
    rows = list(csv.DictReader(table.open()))
    return rows[0] if rows else None


def finished(row: dict | None) -> bool:
    return row is not None and row["verdict"] not in ("unfinished", "missing")


def run_point(mode: Mode, point: Point, threads: int) -> dict:
    """Runs (or resumes, or just tabulates) one point and returns its sweep.csv row."""
    sweep = point_sweep(mode, point)
    folder = mode.work / "points" / point.name
    row = read_row(folder)
    if finished(row):
        return row
    log = (mode.work / "points" / f"{point.name}.log").open("a")
    proc = subprocess.run(
        [str(SIM), "sweep", str(sweep), "-o", str(folder), "--jobs", "1",
         "--threads", str(threads), "--quiet"],
        stdout=log, stderr=log)
    if proc.returncode == 130:
        raise KeyboardInterrupt
    if proc.returncode != 0:
        raise SystemExit(f"study: {point.name} failed (exit {proc.returncode}); see {log.name}")
    row = read_row(folder)
    if not finished(row):
        raise SystemExit(f"study: {point.name} ended without a verdict; see {log.name}")
    return row


# ------------------------------------------------------------------------------------------
# The map


FLOWING_FAST = ("accelerating", "blow-up")


def grid(lo: float, hi: float, step: float) -> list:
    n = round((hi - lo) / step)
    return [round(lo + k * step, 3) for k in range(n + 1)]


def regime_edge(lower: str, upper: str) -> bool:
    """Whether neighbouring verdicts bracket a change of regime: arrested below a flowing
    run, or accelerating above a steady or undetermined one (undetermined is no regime)."""
    return (lower == "arrested") != (upper == "arrested") or (
        (lower in FLOWING_FAST) != (upper in FLOWING_FAST))


def map_wanted(mode: Mode, zeta: float, known: dict) -> list:
    """The angles still to run for ζ, given the verdicts `known` (θ → verdict) so far.

    A function of the verdicts alone, so a resumed study asks for the same points."""
    start = START_DEG.get(zeta, 30.0)
    if not known:
        return [start]
    # The bracket and the fill stay on the lattice start + k·fill (k·search without a
    # fill); refined angles between lattice points do not move it.
    step = mode.fill or mode.search
    angles = sorted(t for t in known if abs((t - start) / step - round((t - start) / step)) < 1e-9)
    arrested = [t for t in angles if known[t] == "arrested"]
    want = []
    if not arrested and angles[0] - mode.search >= LOWEST_DEG:
        want.append(angles[0] - mode.search)
    top_arrest = max(arrested) if arrested else None
    fast = [t for t in angles if known[t] in FLOWING_FAST and (top_arrest is None or t > top_arrest)]
    if not fast and angles[-1] + mode.search <= HIGHEST_DEG:
        want.append(angles[-1] + mode.search)
    if top_arrest is not None and mode.fill:
        # Below the highest angle known the fill is needed whatever lies above: fill it
        # while the search goes on, so that runs go side by side.
        between = grid(top_arrest, min(fast) if fast else angles[-1], mode.fill)
        want += [t for t in between if t not in known]
        if fast and mode.refine and all(t in known for t in between):
            for lo, hi in zip(between, between[1:]):
                if regime_edge(known[lo], known[hi]):
                    want += [t for t in grid(lo, hi, mode.refine)[1:-1] if t not in known]
    return [round(t, 3) for t in want if t not in known]


# ------------------------------------------------------------------------------------------
# The scheduler: points run `jobs` at a time, new ones planned as verdicts arrive


class Study:
    def __init__(self, mode: Mode, jobs: int):
        self.mode = mode
        self.jobs = jobs
        self.rows: dict[Point, dict] = {}
        self.started = time.monotonic()

    def verdicts(self, zeta: float, variant: str = "map") -> dict:
        return {p.theta: r["verdict"] for p, r in self.rows.items()
                if p.zeta == zeta and p.variant == variant}

    def map_complete(self, zeta: float) -> bool:
        return not map_wanted(self.mode, zeta, self.verdicts(zeta))

    def wanted(self) -> list:
        """The points to run next, the long finite-size runs first."""
        want = []
        if self.mode.finite_size:
            steady = finite_size_point(self)
            if steady is not None:
                want += [Point(steady.zeta, steady.theta, v) for v in ("wide", "seed-2")]
        # One point of each ζ in turn, so that every ζ's chain of angles advances at once.
        per_zeta = [[Point(z, t) for t in map_wanted(self.mode, z, self.verdicts(z))]
                    for z in self.mode.zetas]
        for k in range(max(map(len, per_zeta), default=0)):
            want += [points[k] for points in per_zeta if k < len(points)]
        return [p for p in want if p not in self.rows]

    def load_map(self):
        """Every finished map point in the work folder (angles an earlier plan asked for
        count too: they are runs of the same scenes)."""
        for folder in sorted((self.mode.work / "points").glob("zeta-*_theta-*_map")):
            zeta, theta = re.match(r"zeta-([\d.]+)_theta-([\d.]+)_map$", folder.name).groups()
            row = read_row(folder)
            if float(zeta) in self.mode.zetas and finished(row):
                self.rows[Point(float(zeta), float(theta))] = row

    def load_finished_variants(self):
        """The finished finite-size runs (for a report of a study that is not done)."""
        p = finite_size_point(self)
        for variant in ("wide", "seed-2") if p else ():
            q = Point(p.zeta, p.theta, variant)
            row = read_row(self.mode.work / "points" / q.name)
            if finished(row):
                self.rows[q] = row

    def run(self):
        self.load_map()
        threads = 1 if self.jobs > 1 else os.cpu_count() or 1
        with ThreadPoolExecutor(self.jobs) as pool:
            running = {}
            while True:
                for p in self.wanted():
                    if len(running) >= self.jobs:
                        break
                    if p not in running.values():
                        running[pool.submit(run_point, self.mode, p, threads)] = p
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    p = running.pop(fut)
                    self.rows[p] = fut.result()
                    self.progress(p, len(running))

    def progress(self, p: Point, running: int):
        r = self.rows[p]
        vx = r.get("vx_over_sqrt_gd") or "-"
        print(f"study: {p.name}: {r['verdict']} (t = {float(r['end_time']):.1f}, "
              f"v_x/sqrt(gd) {vx[:6]}, {float(r['wall_s'] or 0):.0f} s) | {len(self.rows)} done, "
              f"{running} still running, {elapsed(time.monotonic() - self.started)} elapsed",
              file=sys.stderr, flush=True)


def elapsed(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"


def finite_size_point(study: Study) -> Point | None:
    """The map point checked in a wider cell and with another seed: ζ = 1.5's steady angle
    nearest the middle of its steady runs, once its map is complete."""
    zeta = 1.5 if 1.5 in study.mode.zetas else study.mode.zetas[0]
    if not study.map_complete(zeta):
        return None
    steady = sorted(t for t, v in study.verdicts(zeta).items() if v == "steady")
    if not steady:
        return None
    centre = (steady[0] + steady[-1]) / 2
    return Point(zeta, min(steady, key=lambda t: (abs(t - centre), t)))


def analysis_point(study: Study, zeta: float) -> Point | None:
    """The steady map point of ζ analysed for Fig. 2/3: the common angle steady for every
    ζ when there is one (nearest the middle of them), else this ζ's steady angle nearest the
    middle of its steady range."""
    steady = {z: sorted(t for t, v in study.verdicts(z).items() if v == "steady")
              for z in study.mode.zetas}
    if not steady[zeta]:
        return None
    common = set.intersection(*(set(s) for s in steady.values())) if all(steady.values()) else set()
    if common and all(study.map_complete(z) for z in study.mode.zetas):
        mid = sorted(common)[len(common) // 2]
        return Point(zeta, mid)
    s = steady[zeta]
    centre = (s[0] + s[-1]) / 2
    return Point(zeta, min(s, key=lambda t: (abs(t - centre), t)))


# ------------------------------------------------------------------------------------------
# Coarse-graining: chute-cg over the recorded steady window and over its blocks


def cg_profile(files, out: Path, widths, mass: str, window=None) -> dict:
    """chute-cg profile into `out` (skipped when done); returns the metadata."""
    meta = out / "metadata.json"
    if not meta.exists():
        cmd = [str(CG), "profile", *map(str, files), "-o", str(out), "--quiet",
               "--w", ",".join(f"{w:.6g}" for w in widths), "--mass", mass]
        if window:
            cmd += ["--t-min", repr(window[0]), "--t-max", repr(window[1]), "--no-plots", "--no-direct"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"study: chute-cg failed on {files[0]}:\n{proc.stderr}")
    return json.loads(meta.read_text())


def read_profiles(out: Path) -> dict:
    """profiles.csv as {w: {column: [values]}} (missing cells are None)."""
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
    """Bulk σ^k_xx, T^k_xx and T^k_direct,xx against w for one steady run, over the whole
    steady window and over its blocks."""

    widths: list
    bulk: tuple
    window: tuple
    frames: int
    whole: dict  # column → bulk mean per width
    blocks: list  # per block: column → bulk mean per width
    d_y: dict  # mass model → bulk D_y per width
    kernel_moment: list  # D_y of a sphere (the kernel's second moment) per width

    def spread(self, column: str, upto: int) -> tuple:
        """Relative spread over widths [0, upto] and its standard error from the blocks (the
        spread of each block: the widths share the particles, so this error is small)."""
        value = relative_spread(self.whole[column][: upto + 1])
        per_block = [relative_spread(b[column][: upto + 1]) for b in self.blocks]
        return value, std_error(per_block)

    def value_error(self, column: str, upto: int) -> float:
        """The largest relative standard error, over widths [0, upto], of the bulk value itself
        from its block means: the statistical error of the quantity that is compared."""
        return max(std_error([b[column][i] for b in self.blocks]) / abs(self.whole[column][i])
                   for i in range(upto + 1))


COLUMNS = ("sigma_k_xx", "T_k_xx", "sigma_k_zz")


def kinetic_analysis(files, out: Path, widths, blocks: int, mass: str = "segment") -> KineticAnalysis:
    """chute-cg over the steady window (with `mass` and with point mass, for D_y) and over
    `blocks` equal sub-windows of it; bulk means over the middle half of the layer's mass."""
    meta = cg_profile(files, out / mass, widths, mass)
    prof = read_profiles(out / mass)
    lo, hi = bulk_range(prof)
    ws = sorted(prof)

    def bulk(p, columns):
        return {c: [bulk_mean(p[w], c, lo, hi) for w in ws] for c in columns}

    whole = bulk(prof, COLUMNS + ("T_k_direct_xx",))
    d_y = {mass: bulk(prof, ["D_y"])["D_y"]}
    if mass != "point":
        cg_profile(files, out / "point", widths, "point")
        d_y["point"] = bulk(read_profiles(out / "point"), ["D_y"])["D_y"]
    t0, t1 = steady_window(meta)
    per_block = []
    for b in range(blocks):
        win = (t0 + (t1 - t0) * b / blocks, t0 + (t1 - t0) * (b + 1) / blocks)
        cg_profile(files, out / f"block-{b}", widths, mass, win)
        per_block.append(bulk(read_profiles(out / f"block-{b}"), COLUMNS))
    moments = [m for _, m in sorted(meta["kernel_second_moments"])]
    return KineticAnalysis(ws, (lo, hi), (t0, t1), meta["frames"], whole, per_block, d_y, moments)


def point_files(mode: Mode, p: Point) -> list:
    folder = mode.work / "points" / p.name / "points"
    return sorted(folder.glob("*.mcap"), key=lambda f: (len(f.name), f.name))


# ------------------------------------------------------------------------------------------
# Wall time and load over the parts of a study (a killed study is continued in parts)


class Ledger:
    """The parts of a study: start, wall seconds, child CPU seconds and the load average,
    rewritten every 30 s so that a killed part keeps its time."""

    def __init__(self, path: Path):
        self.path = path
        self.parts = json.loads(path.read_text())["parts"] if path.exists() else []
        self.t0 = time.monotonic()
        self.loads = []
        self.part = {"started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                     "wall_s": 0.0, "cpu_s": 0.0, "load": None}
        self.parts.append(self.part)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.beat, daemon=True)
        self.thread.start()

    def update(self):
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        self.loads.append(os.getloadavg()[0])
        self.part.update(wall_s=time.monotonic() - self.t0, cpu_s=usage.ru_utime + usage.ru_stime,
                         load=sum(self.loads) / len(self.loads))
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"parts": self.parts}, indent=1))
        tmp.replace(self.path)

    def beat(self):
        while not self.stop.wait(30.0):
            self.update()

    def close(self):
        self.stop.set()
        self.update()

    def totals(self) -> dict:
        return {"parts": len(self.parts), "wall_s": sum(p["wall_s"] for p in self.parts),
                "cpu_s": sum(p["cpu_s"] for p in self.parts),
                "load": max((p["load"] or 0) for p in self.parts)}


# ------------------------------------------------------------------------------------------
# Plots (matplotlib, headless)

VERDICT_STYLE = {
    "arrested": ("s", "tab:blue"),
    "steady": ("o", "tab:green"),
    "undetermined": ("D", "tab:gray"),
    "relaxing": ("v", "tab:purple"),
    "accelerating": ("^", "tab:red"),
    "blow-up": ("x", "black"),
}


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, folder: Path, name: str) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(folder / f"{name}.png", dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    return f"{name}.png"


def fnum(row: dict, key: str) -> float | None:
    v = row.get(key)
    return float(v) if v not in (None, "") else None


def plot_map(study: Study, folder: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 0.7 * len(study.mode.zetas) + 1.6))
    shown = set()
    for i, z in enumerate(study.mode.zetas):
        for t, v in sorted(study.verdicts(z).items()):
            m, c = VERDICT_STYLE.get(v, ("?", "black"))
            ax.scatter([t], [i], marker=m, color=c, s=60, label=None if v in shown else v)
            shown.add(v)
    ax.set_yticks(range(len(study.mode.zetas)), [f"ζ = {z:g}" for z in study.mode.zetas])
    ax.set_xlabel("inclination θ (degrees)")
    ax.set_ylim(-0.6, len(study.mode.zetas) - 0.4)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=5, frameon=False)
    ax.set_title("regime of each run (chute-sim's verdict)")
    return save(fig, folder, "regime_map")


def plot_flow(study: Study, folder: Path) -> str:
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for z in study.mode.zetas:
        pts = sorted((p.theta, r) for p, r in study.rows.items()
                     if p.zeta == z and p.variant == "map" and r["verdict"] == "steady")
        if not pts:
            continue
        th = [t for t, _ in pts]
        a1.errorbar(th, [fnum(r, "vx_over_sqrt_gd") for _, r in pts],
                    [fnum(r, "vx_over_sqrt_gd_err") or 0 for _, r in pts], marker="o", capsize=3,
                    label=f"ζ = {z:g}")
        ph = [(t, fnum(r, "phi"), fnum(r, "phi_err") or 0) for t, r in pts if fnum(r, "phi")]
        a2.errorbar([x[0] for x in ph], [x[1] for x in ph], [x[2] for x in ph], marker="o",
                    capsize=3, label=f"ζ = {z:g}")
    a1.set_xlabel("θ (degrees)"), a1.set_ylabel("⟨v_x⟩ / √(g d)")
    a2.set_xlabel("θ (degrees)"), a2.set_ylabel("bulk solid fraction φ")
    a1.legend(), a2.legend()
    a1.set_title("steady runs"), a2.set_title("steady runs")
    return save(fig, folder, "flow_vs_theta")


def steady_edges(study: Study, z: float) -> dict:
    """The map's bracket of the steady window: the highest arrested angle, the lowest and
    highest steady angles, the lowest accelerating angle above the arrest."""
    v = study.verdicts(z)
    arrested = [t for t, x in v.items() if x == "arrested"]
    top = max(arrested) if arrested else None
    steady = sorted(t for t, x in v.items() if x == "steady" and (top is None or t > top))
    fast = [t for t, x in v.items() if x in FLOWING_FAST and (top is None or t > top)]
    return {"arrest": top, "steady_lo": steady[0] if steady else None,
            "steady_hi": steady[-1] if steady else None, "accel": min(fast) if fast else None,
            "undetermined": sorted(t for t, x in v.items() if x == "undetermined")}


def plot_edges(study: Study, folder: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([0.97, 0.97], [20, 26], color="gray", lw=6, alpha=0.5,
            label="spheres, Silbert et al. 2001: steady ≈ 20–26°")
    for z in study.mode.zetas:
        e = steady_edges(study, z)
        steady = [t for t, v in study.verdicts(z).items() if v == "steady"]
        if e["steady_lo"] is not None:
            ax.plot([z, z], [e["steady_lo"], e["steady_hi"]], color="tab:green", lw=2, alpha=0.6)
        ax.scatter([z] * len(steady), steady, marker="o", color="tab:green", s=25)
        if e["arrest"] is not None:
            ax.scatter([z], [e["arrest"]], marker="s", color="tab:blue")
        if e["accel"] is not None:
            ax.scatter([z], [e["accel"]], marker="^", color="tab:red")
    ax.scatter([], [], marker="o", color="tab:green", label="steady runs")
    ax.scatter([], [], marker="s", color="tab:blue", label="highest arrested")
    ax.scatter([], [], marker="^", color="tab:red", label="lowest accelerating")
    ax.set_xlabel("aspect ratio ζ"), ax.set_ylabel("θ (degrees)")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("the steady window against ζ")
    return save(fig, folder, "steady_window")


def plot_profiles(analyses: dict, folder: Path, column: str, name: str, label: str,
                  dashed: str | None = None) -> str:
    plt = pyplot()
    zs = list(analyses)
    cols = 2 if len(zs) > 1 else 1
    rows = (len(zs) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4 * rows), squeeze=False)
    for ax, z in zip(axes.flat, zs):
        a, out, d, theta = analyses[z]
        prof = read_profiles(out)
        for i, w in enumerate(a.widths):
            cols_w = prof[w]
            ys = [y / d for y, v in zip(cols_w["y"], cols_w[column]) if v is not None]
            vs = [v for v in cols_w[column] if v is not None]
            line, = ax.plot(vs, ys, lw=1.1, label=f"w = {w / d:.2g} d")
            if dashed:
                dv = [(y / d, v) for y, v in zip(cols_w["y"], cols_w[dashed]) if v is not None]
                ax.plot([v for _, v in dv], [y for y, _ in dv], ls="--", lw=1.1, color=line.get_color())
        ax.axhspan(a.bulk[0] / d, a.bulk[1] / d, color="gray", alpha=0.1, label="bulk")
        ax.set_ylim(0, layer_top(prof) / d + 1)
        ax.set_title(f"ζ = {z:g}, θ = {theta:g}°")
        ax.set_xlabel(label), ax.set_ylabel("y / d")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(zs):]:
        ax.set_visible(False)
    fig.tight_layout()
    return save(fig, folder, name)


def layer_top(profiles: dict) -> float:
    """The highest grid point where the largest width still sees 0.1 % of its peak density."""
    cols = profiles[max(profiles)]
    peak = max(r or 0.0 for r in cols["rho"])
    return max(y for y, r in zip(cols["y"], cols["rho"]) if (r or 0.0) > 1e-3 * peak)


def plot_inset(analyses: dict, folder: Path) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for z, (a, _, d, _) in analyses.items():
        wd = [w / d for w in a.widths]
        seg = [x / m for x, m in zip(a.d_y["segment"], a.kernel_moment)]
        pt = [x / m for x, m in zip(a.d_y["point"], a.kernel_moment)]
        line, = ax.plot(wd, seg, marker="o", label=f"ζ = {z:g}, segment")
        ax.plot(wd, pt, marker="x", ls="--", color=line.get_color(), label=f"ζ = {z:g}, point")
    ax.set_xscale("log")
    ax.set_xlabel("w / d"), ax.set_ylabel("D_y(ζ) / D_y(1)")
    ax.legend(fontsize=7)
    ax.set_title("bulk D_y over the sphere's (the kernel moment)")
    return save(fig, folder, "inset_D")


def plot_structure(analyses: dict, folder: Path, w_pick: float) -> list:
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(15, 4), sharey=True)
    spec = [("solid_fraction", "φ"), ("V_x", "V_x / √(g d)"), ("S", "nematic order S"),
            ("director_angle", "director angle to x (degrees)")]
    for z, (a, out, d, _) in analyses.items():
        prof = read_profiles(out)
        w = min(a.widths, key=lambda x: abs(x / d - w_pick))
        cols = prof[w]
        for ax, (c, lab) in zip(axes, spec):
            scale = 1 / math.sqrt(d) if c == "V_x" else 1.0  # g = 1 in the scenes
            pts = [(v * scale, y / d) for y, v in zip(cols["y"], cols[c]) if v is not None]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=f"ζ = {z:g}")
            ax.set_xlabel(lab)
    axes[0].set_ylabel("y / d")
    axes[0].set_ylim(0, max(layer_top(read_profiles(out)) / d for _, out, d, _ in analyses.values()) + 1)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"structure at w = {w_pick:g} d")
    fig.tight_layout()
    first = save(fig, folder, "structure")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for z, (a, out, d, _) in analyses.items():
        with (out / "orientation.csv").open() as f:
            reader = csv.reader(f)
            next(reader)
            rows = [[float(c) for c in r] for r in reader if r]
        ax.plot([(r[0] + r[1]) / 2 for r in rows], [r[2] for r in rows], label=f"ζ = {z:g}")
    ax.set_xlabel("angle of the rod's x–y projection to x (degrees)")
    ax.set_ylabel("probability density (1/degree)")
    ax.legend(fontsize=8)
    return [first, save(fig, folder, "orientation")]


# ------------------------------------------------------------------------------------------
# The report


def pm(value, err, digits=3) -> str:
    if value is None:
        return ""
    if err is None:
        return f"{value:.{digits}g}"
    return f"{value:.{digits}g} ± {err:.2g}"


def angle_range(lo: float, hi: float) -> str:
    return f"{lo:g}°" if lo == hi else f"{lo:g}–{hi:g}°"


def window_text(e: dict) -> str:
    parts = []
    if e["arrest"] is not None:
        parts.append(f"arrested ≤ {e['arrest']:g}°")
    if e["steady_lo"] is not None:
        parts.append(f"steady {angle_range(e['steady_lo'], e['steady_hi'])}")
    if e["accel"] is not None:
        parts.append(f"accelerating ≥ {e['accel']:g}°")
    if e["undetermined"]:
        parts.append("undetermined at " + ", ".join(f"{t:g}°" for t in e["undetermined"]))
    return "; ".join(parts) or "nothing classified"


def machine_text(ledger: Ledger) -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    t = ledger.totals()
    return (f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}); wall time {elapsed(t['wall_s'])} "
            f"in {t['parts']} part(s), {t['cpu_s'] / 3600:.2f} core-hours of child CPU time, "
            f"load average (1 min, mean over each part, the highest part) {t['load']:.2f}")


def map_table(study: Study) -> list:
    lines = ["| ζ | θ | verdict | steady from / averaging window | ⟨v_x⟩/√(g d) | bulk φ | run length | wall |",
             "|---|---|---|---|---|---|---|---|"]
    for p, r in sorted(study.rows.items(), key=lambda x: (x[0].variant != "map", x[0].zeta, x[0].theta, x[0].variant)):
        if p.variant != "map":
            continue
        win = ""
        if fnum(r, "average_from") is not None:
            win = f"{fnum(r, 'steady_start'):.1f} / {fnum(r, 'average_from'):.1f}–{fnum(r, 'average_to'):.1f}"
        lines.append(
            f"| {p.zeta:g} | {p.theta:g}° | {r['verdict']} | {win} | "
            f"{pm(fnum(r, 'vx_over_sqrt_gd'), fnum(r, 'vx_over_sqrt_gd_err'))} | "
            f"{pm(fnum(r, 'phi'), fnum(r, 'phi_err'))} | {float(r['end_time']):.1f} | "
            f"{float(r['wall_s'] or 0):.0f} s |")
    return lines


def spread_cells(a: KineticAnalysis, column: str, upto: int) -> str:
    v, e = a.spread(column, upto)
    return f"{100 * v:.1f} ± {100 * e:.1f} %"


def spread_table(analyses: dict, mode: Mode) -> list:
    half = half_index(mode)
    top = len(mode.w_over_d) - 1
    lines = ["| ζ | θ | window (frames) | bulk y/d | σ^k_xx spread, w ≤ d/2 | w ≤ d | σ^k_xx error "
             "| T^k_xx spread, w ≤ d/2 | w ≤ d | T^k_xx error | T^k_direct,xx spread, w ≤ d | σ^k_zz spread, w ≤ d |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for z, (a, _, d, theta) in analyses.items():
        cells = [spread_cells(a, "sigma_k_xx", half), spread_cells(a, "sigma_k_xx", top),
                 f"{100 * a.value_error('sigma_k_xx', top):.1f} %",
                 spread_cells(a, "T_k_xx", half), spread_cells(a, "T_k_xx", top),
                 f"{100 * a.value_error('T_k_xx', top):.1f} %",
                 f"{100 * relative_spread(a.whole['T_k_direct_xx']):.1f} %",
                 spread_cells(a, "sigma_k_zz", top)]
        lines.append(f"| {z:g} | {theta:g}° | {a.window[0]:.1f}–{a.window[1]:.1f} ({a.frames}) | "
                     f"{a.bulk[0] / d:.1f}–{a.bulk[1] / d:.1f} | " + " | ".join(cells) + " |")
    return lines


def half_index(mode: Mode) -> int:
    """The index of w = d/2 among the widths (the largest below d when d/2 is not one)."""
    return mode.w_over_d.index(0.5) if 0.5 in mode.w_over_d else len(mode.w_over_d) - 2


def bulk_values_table(analyses: dict) -> list:
    lines = ["| ζ | w/d | σ^k_xx | T^k_xx | T^k_direct,xx | σ^k_zz | D_y segment / sphere | D_y point / sphere |",
             "|---|---|---|---|---|---|---|---|"]
    for z, (a, _, d, _) in analyses.items():
        for i, w in enumerate(a.widths):
            lines.append(
                f"| {z:g} | {w / d:.2g} | {a.whole['sigma_k_xx'][i]:.4g} | {a.whole['T_k_xx'][i]:.4g} | "
                f"{a.whole['T_k_direct_xx'][i]:.4g} | {a.whole['sigma_k_zz'][i]:.4g} | "
                f"{a.d_y['segment'][i] / a.kernel_moment[i]:.4g} | {a.d_y['point'][i] / a.kernel_moment[i]:.4g} |")
    return lines


def window_motion(study: Study) -> str:
    """A sentence on how the steady window moves with ζ, from the map's edges."""
    edges = [(z, steady_edges(study, z)) for z in study.mode.zetas]
    known = [(z, e) for z, e in edges if e["steady_lo"] is not None]
    if len(known) < 2:
        return "Too few aspect ratios have steady runs to say how the window moves with ζ."
    (z0, e0), (z1, e1) = known[0], known[-1]
    return (f"From ζ = {z0:g} to ζ = {z1:g} the lowest steady angle goes from {e0['steady_lo']:g}° "
            f"to {e1['steady_lo']:g}° and the highest from {e0['steady_hi']:g}° to {e1['steady_hi']:g}° "
            f"(per ζ: " + "; ".join(f"{z:g}: {angle_range(e['steady_lo'], e['steady_hi'])}" for z, e in known)
            + "). For spheres with this contact law Silbert et al. (2001) report steady flow between "
            "about 20° and 26° for deep layers; ζ = 1.01 here is "
            + (f"steady over {angle_range(known[0][1]['steady_lo'], known[0][1]['steady_hi'])}" if known[0][0] < 1.1 else "not mapped")
            + " at this depth (a thinner layer arrests at a higher angle: h_stop(θ), Pouliquen 1999).")


def common_angle_text(study: Study, analyses: dict) -> str:
    """Whether the Fig. 2/3 runs share one angle, as the paper's do."""
    thetas = sorted({a[3] for a in analyses.values()})
    if len(thetas) == 1:
        return f"Every ζ is analysed at θ = {thetas[0]:g}°, steady for each."
    return ("No angle of the map is steady for every ζ, so each ζ is analysed at its own "
            "steady angle nearest the middle of its steady runs ("
            + ", ".join(f"ζ = {z:g}: {a[3]:g}°" for z, a in analyses.items()) + ").")


def spread_reading(analyses: dict, mode: Mode) -> str:
    half, out = half_index(mode), []
    for z, (a, _, d, theta) in analyses.items():
        top = len(a.widths) - 1
        s, se = a.spread("sigma_k_xx", half)
        t, te = a.spread("T_k_xx", half)
        s1, _ = a.spread("sigma_k_xx", top)
        t1, te1 = a.spread("T_k_xx", top)
        err = a.value_error("T_k_xx", half)
        within = "within" if t <= err else "beyond"
        out.append(
            f"ζ = {z:g} (θ = {theta:g}°): over w = d/20 … d/2 σ^k_xx spreads by {100 * s:.0f} % and "
            f"T^k_xx by {100 * t:.1f} %, {within} T^k_xx's statistical error of {100 * err:.1f} % "
            f"(the paired error of the spread, {100 * te:.1f} %, resolves it: {t / te:.0f} σ); "
            f"up to w = d, {100 * s1:.0f} % and {100 * t1:.1f} ± {100 * te1:.1f} %.")
    return " ".join(out)


def write_report(study: Study, analyses: dict, finite: dict, ledger: Ledger, command: str):
    mode = study.mode
    docs = mode.docs
    figs = docs / "study" if mode.name != "quick" else docs
    rel = "study/" if mode.name != "quick" else ""
    pics = {"map": plot_map(study, figs), "flow": plot_flow(study, figs), "edges": plot_edges(study, figs)}
    if analyses:
        pics["fig2"] = plot_profiles(analyses, figs, "sigma_k_xx", "fig2_sigma_k_xx", "σ^k_xx (M L⁻¹ T⁻²)")
        pics["fig3"] = plot_profiles(analyses, figs, "T_k_xx", "fig3_T_k_xx",
                                     "T^k_xx (solid), T^k_direct,xx (dashed)", dashed="T_k_direct_xx")
        pics["zz"] = plot_profiles(analyses, figs, "sigma_k_zz", "sigma_k_zz", "σ^k_zz (M L⁻¹ T⁻²)")
        pics["inset"] = plot_inset(analyses, figs)
        pics["structure"], pics["orientation"] = plot_structure(analyses, figs, 0.5)
    scenes = ", ".join(f"`{mode.scene_dir}/zeta-{zeta_name(z)}.toml`" for z in mode.zetas)
    L = [f"# The study: regimes over θ and ζ, and the kinetic stress of steady flows ({mode.name} mode)",
         "",
         f"Written by `{command}` on {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}; "
         "every number below comes from the runs of that command (their files are in "
         f"`{mode.work.relative_to(ROOT) if mode.work.is_relative_to(ROOT) else mode.work}`).",
         f"Machine: {machine_text(ledger)}.",
         "",
         *incomplete_notice(study),
         "## 1. Regime map",
         "",
         f"Scenes {scenes} (cells at least 8 rod diameters d = l/ζ and 4 l wide, the same mass "
         "per base area, 18.4 m_total per l², for every ζ; the slab base; the paper's particles "
         "and contact law), each angle one run of `chute-sim sweep` until steady "
         f"(`run.until = \"steady\"`, at most {mode.max_duration:g} time units √(l/g), "
         "the regime monitor's defaults: 14.1-unit windows, 1 % of g sin θ; "
         "[sim.md](sim.md#the-regime-monitor)). Angles start at one per ζ and step outward by "
         f"{mode.search:g}° until the layer arrests below and accelerates above"
         + (f", then every {mode.fill:g}° in between" if mode.fill else "")
         + (f", then {mode.refine:g}° between neighbours where the regime changes (arrested to "
            "flowing, steady or undetermined to accelerating)" if mode.refine else "")
         + ". An accelerating verdict is the monitor's at the end of the run.",
         "",
         f"![regime map]({rel}{pics['map']})",
         "",
         "| ζ | regimes |", "|---|---|"]
    L += [f"| {z:g} | {window_text(steady_edges(study, z))} |" for z in mode.zetas]
    L += ["", window_motion(study), "",
          f"![flow against θ]({rel}{pics['flow']})", "",
          f"![steady window against ζ]({rel}{pics['edges']})", "",
          "Errors are the block-averaged standard errors of the run's averaging window "
          "([sweep.md](sweep.md#the-table)).", ""]
    L += map_table(study)
    if analyses:
        wd = ", ".join(f"{w:g}" for w in mode.w_over_d)
        L += ["", "## 2.–4. Kinetic stress against the CG width (Fig. 2 and 3 analogs, the D inset)", "",
              "For each ζ one steady run of the map (the angle chosen steady for every ζ when one "
              "is, else the steady angle nearest the middle of that ζ's steady runs), "
              f"`chute-cg profile` with w/d = {wd}, segment mass (8 elements along the core, so "
              "D_y depends on ζ as in the paper), over the steady window the run recorded. "
              "Bulk: the heights holding the middle half of the flowing mass. Spread: "
              "(max − min)/mean over the widths of the bulk means; its error is the standard error "
              f"of the same spread over {mode.blocks} equal blocks of the window (chute-cg run on each block).",
              "", common_angle_text(study, analyses), "", spread_reading(analyses, mode), ""]
        L += spread_table(analyses, mode)
        L += ["", f"![sigma_k_xx]({rel}{pics['fig2']})", "", f"![T_k_xx]({rel}{pics['fig3']})", "",
              "σ^k_zz (the paper's Fig. 3), for which T^γ_zz ≈ 0:", "", f"![sigma_k_zz]({rel}{pics['zz']})", "",
              f"![D inset]({rel}{pics['inset']})", "",
              "Bulk values (the whole window):", ""]
        L += bulk_values_table(analyses)
        L += ["", "## 5. Structure", "",
              "From the same runs at w = d/2 (segment mass): solid fraction, velocity, the nematic "
              "order S (largest eigenvalue of Q) and the director's angle to the flow, and the "
              "distribution of the rods' x–y projection angle over the layer. Where S is small "
              "(near-spheres) the director is not defined and its angle is noise.", "",
              f"![structure]({rel}{pics['structure']})", "", f"![orientation]({rel}{pics['orientation']})", ""]
    if finite:
        p = finite_size_point(study)
        L += ["## 6. Finite size and chaos", "",
              f"ζ = {p.zeta:g} at {p.theta:g}° (its steady angle nearest the middle of its steady runs) "
              "again in a cell 1.5× wider in x and z (2.25× the rods, the same depth) and with seed 2 "
              "(another insertion and base):", "",
              "| run | verdict | averaging window | ⟨v_x⟩/√(g d) | bulk φ |", "|---|---|---|---|---|"]
        for label, r in finite.items():
            win = (f"{fnum(r, 'average_from'):.1f}–{fnum(r, 'average_to'):.1f}"
                   if fnum(r, "average_from") is not None else "")
            L.append(f"| {label} | {r['verdict']} | {win} | "
                     f"{pm(fnum(r, 'vx_over_sqrt_gd'), fnum(r, 'vx_over_sqrt_gd_err'))} | "
                     f"{pm(fnum(r, 'phi'), fnum(r, 'phi_err'))} |")
        L += ["", finite_reading(finite), ""]
    runs = list(study.rows.values())
    run_wall = sum(float(r["wall_s"] or 0) for r in runs)
    simulated = sum(float(r["end_time"]) for r in runs)
    L += ["## 7. Cost", "", f"{machine_text(ledger)}.", "",
          f"{len(runs)} runs, {simulated:.0f} time units simulated in {run_wall / 60:.0f} min of run "
          f"wall time (each run on one thread, {study.jobs} side by side; per run: the wall column of the map "
          "table); the rest of the wall time is coarse-graining and plotting.", ""]
    docs.mkdir(parents=True, exist_ok=True)
    name = "study.md"
    (docs / name).write_text("\n".join(L) + "\n")
    return docs / name


def incomplete_notice(study: Study) -> list:
    """A warning paragraph when the study still wants runs (a report written with --report)."""
    left = study.wanted()
    left = [p for p in left if not finished(read_row(study.mode.work / "points" / p.name))]
    if not left:
        return []
    return [f"**Not finished:** {len(left)} runs the study still asks for are not done ("
            + ", ".join(p.name for p in left) + "); the same command continues it.", ""]


def finite_reading(finite: dict) -> str:
    base = finite.get("base cell, seed 1")
    out = []
    for label, r in finite.items():
        if r is base:
            continue
        v0, e0 = fnum(base, "vx_over_sqrt_gd"), fnum(base, "vx_over_sqrt_gd_err")
        v1, e1 = fnum(r, "vx_over_sqrt_gd"), fnum(r, "vx_over_sqrt_gd_err")
        same = "the same verdict" if r["verdict"] == base["verdict"] else f"verdict {r['verdict']} against {base['verdict']}"
        if None not in (v0, e0, v1, e1):
            z = abs(v1 - v0) / math.hypot(e0, e1)
            out.append(f"{label}: {same}; ⟨v_x⟩ differs by {100 * (v1 - v0) / v0:+.1f} % ({z:.1f} σ of the two runs' block errors).")
        else:
            out.append(f"{label}: {same}.")
    return " ".join(out) + (" The block errors miss the slow wander of ⟨v_x⟩ over tens of time "
                            "units in these small cells (docs/sim.md, \"The default scene\"), so a "
                            "difference of a few σ between seeds is expected.")


# ------------------------------------------------------------------------------------------
# Entry points


def analyse(study: Study) -> dict:
    mode = study.mode
    analyses = {}
    for z in mode.zetas:
        p = analysis_point(study, z)
        if p is None:
            continue
        d = diameter(scene_file(mode, z))
        out = mode.work / "cg" / p.name
        a = kinetic_analysis(point_files(mode, p), out, [f * d for f in mode.w_over_d], mode.blocks)
        analyses[z] = (a, out / "segment", d, p.theta)
        print(f"study: coarse-grained {p.name}", file=sys.stderr, flush=True)
    return analyses


def finite_rows(study: Study) -> dict:
    p = finite_size_point(study) if study.mode.finite_size else None
    if p is None:
        return {}
    rows = {"base cell, seed 1": study.rows[p]}
    for variant, label in (("wide", "cell 1.5× wider, seed 1"), ("seed-2", "base cell, seed 2")):
        q = Point(p.zeta, p.theta, variant)
        if q in study.rows:
            rows[label] = study.rows[q]
    return rows


def run_study(args) -> int:
    mode = make_mode(args)
    for exe in (SIM, CG):
        if not exe.exists():
            raise SystemExit(f"study: {exe} is missing: build with `cargo build --release` (scripts/study does)")
    mode.work.mkdir(parents=True, exist_ok=True)
    jobs = args.jobs or os.cpu_count() or 1
    print(f"study: {mode.name} mode, ζ = {', '.join(f'{z:g}' for z in mode.zetas)}, {jobs} runs at a time, "
          f"work folder {mode.work}, report into {mode.docs}", file=sys.stderr, flush=True)
    ledger = Ledger(mode.work / "ledger.json")
    study = Study(mode, jobs)
    try:
        if args.report:
            study.load_map()
            study.load_finished_variants()
        else:
            study.run()
        analyses = analyse(study)
        finite = finite_rows(study)
    except KeyboardInterrupt:
        ledger.close()
        print("study: interrupted; the same command continues where this stopped", file=sys.stderr)
        return 130
    ledger.close()
    command = "scripts/study" + (" --quick" if args.quick else "") + (" --gpu" if args.gpu else "")
    path = write_report(study, analyses, finite, ledger, command)
    print(f"study: wrote {path} ({machine_text(ledger)})", file=sys.stderr)
    return 0


def kinetic_spread(args) -> int:
    """The spread of the bulk σ^k_xx and T^k_xx across the given widths for one run, as JSON."""
    a = kinetic_analysis([Path(f) for f in args.files], Path(args.out), args.w, args.blocks)
    top = len(a.widths) - 1
    report = {"widths": a.widths, "bulk": a.bulk, "window": a.window, "frames": a.frames}
    for col in COLUMNS:
        v, e = a.spread(col, top)
        report[col] = {"bulk": a.whole[col], "spread": v, "spread_error": e,
                       "value_error": a.value_error(col, top)}
    print(json.dumps(report, indent=1))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")
    parser.add_argument("--quick", action="store_true", help="two ζ, 4° steps, one steady point each (< 15 min on 2 cores)")
    parser.add_argument("--gpu", action="store_true", help="paper-size scenes/table1 on the GPU engine")
    parser.add_argument("--jobs", type=int, help="runs at a time (default: the CPU count)")
    parser.add_argument("--work", help="work folder (default out/study, out/study-quick, out/study-gpu)")
    parser.add_argument("--docs", help="folder of study.md (default docs/, for --quick the work folder's report/)")
    parser.add_argument("--report", action="store_true",
                        help="write the report from the finished runs only, running nothing (a study in parts: where it stands)")
    ks = sub.add_parser("kinetic-spread", help="spread across w of the bulk σ^k_xx and T^k_xx of a steady run")
    ks.add_argument("files", nargs="+")
    ks.add_argument("--w", type=lambda s: [float(x) for x in s.split(",")], required=True)
    ks.add_argument("--blocks", type=int, default=4)
    ks.add_argument("-o", "--out", required=True)
    args = parser.parse_args()
    if args.command == "kinetic-spread":
        return kinetic_spread(args)
    if args.quick and args.gpu:
        parser.error("--quick and --gpu exclude each other")
    return run_study(args)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.exit(main())
