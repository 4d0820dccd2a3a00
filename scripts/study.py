#!/usr/bin/env python3
"""The paper's study with chute: a regime map over inclination θ and aspect ratio ζ, and the
kinetic-stress figures (Fig. 2 and 3 analogs, the D inset, the structure) of flows that have
reached their plateau, with a table of the paper's claims and what chute finds for each.

Run through `scripts/study` (which builds the programs first). It drives `chute-sim sweep`
(one single-point sweep per map point, so that every point resumes on its own) and
`chute-cg profile`; every number it reports is read from their outputs. The arithmetic here
is bookkeeping on those outputs (scripts/study_cg.py): bulk means of profiles over the
middle half of the layer's mass, spreads across widths, block errors from chute-cg run on
sub-windows, and the fit of the solid fraction's layering.

    scripts/study [--quick] [--jobs N] [--work DIR] [--docs DIR] [--report]
    scripts/study kinetic-spread RUN.mcap --w 0.00625,0.0625 [--blocks 4] -o DIR

The full mode maps the six ζ of the paper's Table 1 (scenes/reduced): angles step outward by
2° from a start per ζ until the layer arrests below and accelerates above, then every pair
of neighbours whose verdicts differ is bisected down to 0.5° (and the flowing range where
it holds too few angles). Two flowing angles per ζ run again with seeds 2 and 3, and the
three seeds are judged together (`chute-sim judge` of replicas): an angle is steady only
when they are steady together. It writes docs/study.md with its plots under docs/study/;
the quick mode maps ζ = 1.5 in 4° steps, with seeds at one angle, and writes its report
into the work folder. A killed
study continues where it stopped when the same command is run again: finished points are
kept, running points resume from their last checkpoint, and the wall time of every part is
summed in the report.
"""

import argparse
import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import study_cg
from study_cg import zeta_name
from study_ledger import Ledger, elapsed

ROOT = Path(__file__).resolve().parent.parent
# The programs: the release build of this checkout, or CHUTE_SIM / CHUTE_CG (the tests).
SIM = Path(os.environ.get("CHUTE_SIM", ROOT / "target" / "release" / "chute-sim"))

# ------------------------------------------------------------------------------------------
# Configuration


@dataclass
class Mode:
    """What one mode of the study runs."""

    name: str
    zetas: list
    scene_dir: str
    # The map: angles start at `START_DEG[ζ]` and step outward by `search` until the layer
    # arrests below and accelerates above; neighbours whose verdicts differ are bisected
    # down to `refine` (None: no bisection).
    search: float
    refine: float | None
    # Keys set in every point's [run] table (the scenes' own plateau-test settings stay
    # unless these override them).
    run: dict
    backend: str
    # Kernel widths of the Fig. 2/3 analysis in units of the particle diameter d = l/ζ.
    w_over_d: list
    blocks: int
    # Seeds of the replicas of a flowing angle (the first is the map's run): the angle is
    # steady when they are steady together (`chute-sim judge` of replicas, model.md §7).
    seeds: list
    finite_size: bool
    docs: Path | None
    work: Path
    # Fixed angles instead of the search and bisection (None: the map): one list for every
    # ζ, or ζ → list.
    angles: list | dict | None = None
    # Whether the steady runs are coarse-grained for Fig. 2/3 (the upper-edge mode only
    # measures their layering).
    kinetic: bool = True
    # Flowing angles per ζ that get replicas (those nearest the middle of the flowing
    # range; None: every one).
    replica_angles: int | None = None
    # Replica sets judged relaxing or undetermined are lengthened by half the run length at
    # a time, up to this many time units (None: never).
    longest_replica: float | None = None
    # Steady angles (seeds together) wanted per ζ: while fewer, and every replica set is
    # decided, the next flowing angle gets seeds too.
    min_steady: int = 0
    # At most this many replica sets per ζ (None: no limit): a shape whose flows do not
    # plateau within `longest_replica` would otherwise get seeds at every flowing angle
    # (ζ = 2.5 on 25 December: six sets, each three runs of 240 time units, none steady).
    max_replica_sets: int | None = None


ZETAS = [1.01, 1.3, 1.5, 2.0, 2.5, 3.0]
# Where each ζ's search starts: inside the steady range the earlier maps found (docs/sim.md).
START_DEG = {1.01: 26.0, 1.3: 30.0, 1.5: 32.0, 2.0: 31.0, 2.5: 32.0, 3.0: 32.0}
LOWEST_DEG, HIGHEST_DEG = 10.0, 60.0
W_OVER_D = [0.05, 0.1, 0.25, 0.5, 1.0]
# The upper-edge check: the 2000-sphere layer (ζ = 1.0, about 18 d deep) and ζ = 1.01 at
# twice the reduced depth (about 13 d), around the reduced scene's upper steady angles.
UPPER_EDGE_DEG = {1.0: [26.0, 27.0, 28.0, 29.0, 30.0], 1.01: [27.0, 28.0, 29.0, 30.0, 31.0]}
# The mass model and velocity field shown both ways for these ζ (1.5: the quick mode's).
BOTH_WAYS_ZETAS = (1.01, 1.5, 3.0)


# The full mode's runs. 160 time units: three seeds of the two plateau flows of
# docs/accuracy-cost.md were steady together over 140 units after 20 of spin-up, where the
# study's earlier 100 left most flowing angles relaxing or undetermined (the mean velocity of
# these cells wanders by ±15 % over 20–50 units, and the truncated transient takes up to 70).
# Δt = t_c/25: within the chaos floor of t_c/50 on every observable of both plateau flows
# there, at 0.56–0.65× the cost, which is what fits the map and its seeds into 3 hours.
# The upper-edge mode runs the same, so that its deeper layers compare with the full mode's.
FULL_RUN = {"max_duration": 160.0, "dt_over_tc": 0.04}
# Their replica sets still relaxing or undetermined at 160 are continued to 240 (the
# replicas' mean of ζ = 1.01 at 30° and ζ = 1.3 at 28° had a transient MSER put past 80 of
# 160, 25 December): bit for bit the longer runs, at half the cost of a set run again.
LONGEST_REPLICA = 240.0


def make_mode(args) -> Mode:
    if args.quick:
        # A test of the whole chain on the one scene that reaches its plateau within 100
        # time units (ζ = 1.5, the default scene: steady from t ≈ 14 at 32°, docs/sim.md);
        # from rest ζ = 1.01 is still relaxing at 80 (26°, measured 2026-12-24).
        mode = Mode("quick", [1.5], "scenes/reduced", 4.0, None, {"max_duration": 100.0},
                    "cpu", W_OVER_D, 4, [1, 2, 3], False, None, ROOT / "out" / "study-quick",
                    replica_angles=1)
    elif args.upper_edge:
        mode = Mode("upper-edge", [1.0, 1.01], "scenes/upper-edge", 2.0, None, dict(FULL_RUN),
                    "cpu", W_OVER_D, 4, [1, 2, 3], False, ROOT / "docs", ROOT / "out" / "study-upper-edge",
                    angles=UPPER_EDGE_DEG, kinetic=False, longest_replica=LONGEST_REPLICA)
    elif args.gpu:
        mode = Mode("gpu", ZETAS, "scenes/table1", 2.0, 0.5, {"max_duration": 300.0}, "gpu",
                    W_OVER_D, 5, [1, 2, 3], True, ROOT / "docs", ROOT / "out" / "study-gpu",
                    replica_angles=3)
    else:
        mode = Mode("full", ZETAS, "scenes/reduced", 2.0, 0.5, dict(FULL_RUN), "cpu",
                    W_OVER_D, 4, [1, 2, 3], True, ROOT / "docs", ROOT / "out" / "study",
                    replica_angles=2, longest_replica=LONGEST_REPLICA, min_steady=2,
                    max_replica_sets=3)
    if args.zetas:
        mode.zetas = args.zetas
    if args.scene_dir:
        mode.scene_dir = str(Path(args.scene_dir).resolve())
    if args.angles:
        mode.angles = sorted(args.angles)
    if args.max_duration:
        mode.run["max_duration"] = args.max_duration
    if args.longest_replica is not None:
        mode.longest_replica = args.longest_replica or None
    if args.work:
        mode.work = Path(args.work).resolve()
    if args.docs:
        mode.docs = Path(args.docs).resolve()
    if mode.docs is None:
        mode.docs = mode.work / "report"
    return mode


def scene_file(mode: Mode, zeta: float) -> Path:
    return ROOT / mode.scene_dir / f"zeta-{zeta_name(zeta)}.toml"


def diameter(mode: Mode, zeta: float) -> float:
    """d = 2r of the scene's particles (d = l/ζ for rods, model.md §2), as chute-sim plans it."""
    return study_cg.scene_facts(scene_file(mode, zeta)).diameter


# ------------------------------------------------------------------------------------------
# Points: one single-point `chute-sim sweep` each


@dataclass(frozen=True)
class Point:
    """One run of the study: a scene at an angle, as a variant of the map."""

    zeta: float
    theta: float
    variant: str = "map"  # "map", "wide" (cell 1.5× wider), "seed-N"

    @property
    def name(self) -> str:
        return f"zeta-{zeta_name(self.zeta)}_theta-{self.theta:.1f}_{self.variant}"

    @property
    def seed(self) -> int:
        return int(self.variant[5:]) if self.variant.startswith("seed-") else 1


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


def toml_value(v) -> str:
    return f'"{v}"' if isinstance(v, str) else repr(v)


def point_sweep(mode: Mode, point: Point, duration: float | None = None) -> Path:
    """Writes the point's sweep file (unchanged when it exists) and returns its path. A
    replica (`duration` given) runs as long as its map run did, so that the replicas share
    one stretch."""
    folder = mode.work / "points"
    folder.mkdir(parents=True, exist_ok=True)
    scene = scene_file(mode, point.zeta)
    if point.variant == "wide":
        wide = folder / f"zeta-{zeta_name(point.zeta)}-wide.toml"
        widened_scene(scene, wide)
        scene = wide
    # A replica records at least its map run's length after any steady window, so that it
    # stops only at that length, or earlier where its bed comes to rest or its flow runs away.
    run = {"until": "steady", **mode.run, "backend": mode.backend}
    if duration:
        run.update(max_duration=duration, average_duration=duration)
    text = (
        f"# {point.name}: written by scripts/study ({mode.name} mode)\n"
        f'scene = "{scene}"\n\n[axes]\ninclination_deg = [{point.theta:.1f}]\nseeds = [{point.seed}]\n\n'
        "[run]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in run.items())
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


def run_point(mode: Mode, point: Point, threads: int, duration: float | None = None) -> dict:
    """Runs (or resumes, or just tabulates) one point and returns its sweep.csv row."""
    sweep = point_sweep(mode, point, duration)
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


@dataclass(frozen=True)
class Lengthening:
    """A finished run of the study to be continued to `duration` time units in all."""

    point: Point
    duration: float


# What `chute-sim resume` says of a part that stopped before its first checkpoint.
NO_CHECKPOINT = "no checkpoint in the file"


def lengthen_run(mode: Mode, point: Point, duration: float) -> dict:
    """Continues `point`'s finished run from the last checkpoint of its last part to
    `duration` time units in all (`chute-sim resume` on one thread, as the sweep ran it: bit
    for bit the longer run) and returns its sweep row, tabulated again from all its parts. A
    run that stops by its own verdict first (`run.until = "steady"`) stops there."""
    folder = mode.work / "points" / point.name
    log = (mode.work / "points" / f"{point.name}.log").open("a")
    env = {**os.environ, "RAYON_NUM_THREADS": "1"}

    def resume(part: Path) -> tuple:
        done = subprocess.run([str(SIM), "resume", str(part), "--duration", f"{duration:g}", "--quiet"],
                              stdout=log, stderr=subprocess.PIPE, text=True, env=env)
        log.write(done.stderr)
        log.flush()
        return done.returncode, done.stderr

    files = point_files(mode, point)
    code, message = resume(files[-1])
    if code not in (0, 130) and len(files) > 1 and NO_CHECKPOINT in message:
        # A part killed before its first checkpoint holds nothing to continue from: the
        # part before it is continued again, into the same name. Any other failure leaves
        # every file as it is.
        files[-1].unlink()
        code, _ = resume(files[-2])
    if code == 130:
        raise KeyboardInterrupt
    if code != 0:
        raise SystemExit(f"study: lengthening {point.name} to {duration:g} failed (exit {code}); see {log.name}")
    sweep = mode.work / "points" / f"{point.name}.toml"
    code = subprocess.run([str(SIM), "sweep", str(sweep), "-o", str(folder), "--collect", "--quiet"],
                          stdout=log, stderr=log).returncode
    row = read_row(folder)
    if code != 0 or not finished(row):
        raise SystemExit(f"study: {point.name} lengthened to {duration:g} has no verdict; see {log.name}")
    return row


def point_files(mode: Mode, p: Point) -> list:
    folder = mode.work / "points" / p.name / "points"
    return sorted(folder.glob("*.mcap"), key=lambda f: (len(f.name), f.name))


# ------------------------------------------------------------------------------------------
# The map


FLOWING_FAST = ("accelerating", "blow-up")


def regime_edge(lower: str, upper: str) -> bool:
    """Whether neighbouring verdicts bracket a change of regime: arrested below a flowing
    run, or accelerating above a steady, relaxing or undetermined one."""
    return (lower == "arrested") != (upper == "arrested") or (
        (lower in FLOWING_FAST) != (upper in FLOWING_FAST))


def flowing_slow(verdict: str) -> bool:
    """Neither arrested nor accelerating: steady, relaxing or undetermined."""
    return verdict != "arrested" and verdict not in FLOWING_FAST


def midpoint(lo: float, hi: float, lattice: float) -> float:
    """The angle halfway between, on the lattice of `lattice` degrees."""
    return round(round((lo + hi) / 2 / lattice) * lattice, 3)


def search_wanted(mode: Mode, zeta: float, known: dict) -> list:
    """The next angles of the outward search: one step below the lowest angle until one
    arrests, one above the highest until one accelerates."""
    angles = sorted(known)
    want = []
    if "arrested" not in known.values() and angles[0] - mode.search >= LOWEST_DEG:
        want.append(angles[0] - mode.search)
    top_arrest = max((t for t in angles if known[t] == "arrested"), default=None)
    fast = [t for t in angles if known[t] in FLOWING_FAST and (top_arrest is None or t > top_arrest)]
    if not fast and angles[-1] + mode.search <= HIGHEST_DEG:
        want.append(angles[-1] + mode.search)
    return want


# The flowing range is filled down to this spacing when it holds too few angles for the
# replicas (at least two).
FILL_DEG = 1.0


def bisect_wanted(mode: Mode, known: dict) -> list:
    """Midpoints of neighbours whose verdicts differ, down to `refine`; once no edge is left
    to bisect and the flowing range holds fewer angles than get replicas (at least two, and
    fewer than two steady), the midpoint of its widest gap (nearest its centre), one at a
    time, down to FILL_DEG."""
    angles = sorted(known)
    pairs = [(lo, hi) for lo, hi in zip(angles, angles[1:]) if hi - lo > mode.refine + 1e-9]
    want = [midpoint(lo, hi, mode.refine) for lo, hi in pairs if regime_edge(known[lo], known[hi])]
    enough = max(2, mode.replica_angles or 2)
    if (want or sum(v == "steady" for v in known.values()) >= 2
            or sum(flowing_slow(v) for v in known.values()) >= enough):
        return want
    gaps = [(lo, hi) for lo, hi in pairs if hi - lo > FILL_DEG + 1e-9
            and flowing_slow(known[lo]) and flowing_slow(known[hi])]
    if not gaps:
        return []
    flowing = [t for t in angles if flowing_slow(known[t])]
    centre = (flowing[0] + flowing[-1]) / 2
    lo, hi = min(gaps, key=lambda g: (-(g[1] - g[0]), abs((g[0] + g[1]) / 2 - centre)))
    return [midpoint(lo, hi, mode.refine)]


def map_wanted(mode: Mode, zeta: float, known: dict) -> list:
    """The angles still to run for ζ, given the verdicts `known` (θ → verdict) so far.

    A function of the verdicts alone, so a resumed study asks for the same points. The
    search and the bisection go on side by side, so that two runs can go at once."""
    if mode.angles:
        fixed = mode.angles.get(zeta, []) if isinstance(mode.angles, dict) else mode.angles
        return [t for t in fixed if t not in known]
    if not known:
        return [START_DEG.get(zeta, 30.0)]
    want = search_wanted(mode, zeta, known)
    if mode.refine:
        want += bisect_wanted(mode, known)
    return sorted({round(t, 3) for t in want if t not in known})


# ------------------------------------------------------------------------------------------
# The scheduler: points run `jobs` at a time, new ones planned as verdicts arrive


class Study:
    def __init__(self, mode: Mode, jobs: int):
        self.mode = mode
        self.jobs = jobs
        self.rows: dict[Point, dict] = {}
        # Map point → its replicas judged together (chute-sim judge --json), once all ran.
        self.judged: dict[Point, dict] = {}
        # Map point name → the length its replica set is brought to (when lengthened), and
        # run name → {"duration": the length it was continued to, "verdict": its own verdict
        # before} (kept in the work folder, so that a resumed study lengthens the same runs).
        self.lengths = self.kept("lengths")
        self.extended = self.kept("extended")
        self.started = time.monotonic()

    def kept(self, name: str) -> dict:
        path = self.mode.work / f"{name}.json"
        return json.loads(path.read_text()) if path.exists() else {}

    def keep(self, name: str):
        path = self.mode.work / f"{name}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(getattr(self, name), indent=1))
        tmp.replace(path)

    def own_verdict(self, p: Point) -> str:
        """The verdict of `p`'s own run as first run (before any lengthening)."""
        return self.extended.get(p.name, {}).get("verdict") or self.rows[p]["verdict"]

    def set_length(self, p: Point) -> float:
        """The length of map point `p`'s replica set: the runs' own, or what it is lengthened to."""
        return self.lengths.get(p.name, self.mode.run["max_duration"])

    def short_members(self, p: Point) -> list:
        """The runs of `p`'s replica set not yet continued to the set's length."""
        base = self.mode.run["max_duration"]
        return [q for q in self.replica_set(p)
                if self.extended.get(q.name, {}).get("duration", base) < self.set_length(p) - 1e-6]

    def scene(self, zeta: float) -> Path:
        """The scene file of ζ."""
        return scene_file(self.mode, zeta)

    def row(self, p: Point) -> dict:
        """A point's row: for a map point with replicas, the row of the replicas judged
        together (study_cg.replica_row); otherwise its own run's sweep row."""
        return self.judged[p]["row"] if p in self.judged else self.rows[p]

    def verdicts(self, zeta: float, variant: str = "map") -> dict:
        return {p.theta: self.row(p)["verdict"] for p in self.rows
                if p.zeta == zeta and p.variant == variant}

    def map_complete(self, zeta: float) -> bool:
        return bool(self.verdicts(zeta)) and not map_wanted(self.mode, zeta, self.verdicts(zeta))

    def replica_set(self, p: Point) -> list:
        """The runs judged together for map point `p`, each `max_duration` long: the map run
        and its other seeds; or, where the map run stopped earlier (steady by itself), every
        seed run again, the first as a replica of its own."""
        early = float(self.rows[p]["end_time"]) < self.mode.run["max_duration"] - 1e-3
        seeds = self.mode.seeds if early else self.mode.seeds[1:]
        return ([] if early else [p]) + [Point(p.zeta, p.theta, f"seed-{s}") for s in seeds]

    def replica_points(self, p: Point) -> list:
        """The replica runs of map point `p` (its set without the map run)."""
        return [q for q in self.replica_set(p) if q != p]

    def replica_files(self, p: Point, parts: bool = False) -> list:
        """The run files of `p`'s replica set, seed by seed: each run's first part (chute-sim
        judge reads the parts beside it), or with `parts` all of them (for chute-cg, which
        concatenates a resumed run's parts)."""
        return [f for q in self.replica_set(p) for f in point_files(self.mode, q)[:None if parts else 1]]

    def judge(self, p: Point):
        """Judges `p` with its replicas once all have run to the set's length (kept in the
        work folder; until then an earlier judgement stands), and lengthens a set judged
        relaxing or undetermined by half the run length, up to the mode's longest."""
        length = self.set_length(p)
        if (self.decided(p)
                or not all(q in self.rows for q in self.replica_points(p)) or self.short_members(p)):
            return
        self.judged[p] = study_cg.judge_replicas(self.replica_files(p),
                                                 self.mode.work / "replicas" / f"{p.name}.json",
                                                 [self.rows[q] for q in [p, *self.replica_points(p)]])
        self.judged[p]["length"] = length
        step = self.mode.run["max_duration"] / 2
        longest = self.mode.longest_replica
        if (longest and self.judged[p]["row"]["verdict"] in ("relaxing", "undetermined")
                and length + step <= longest + 1e-6):
            self.lengths[p.name] = length + step
            self.keep("lengths")

    def decided(self, p: Point) -> bool:
        """Whether map point `p`'s replica set is judged at its full length (no lengthening
        left to do)."""
        return p in self.judged and self.judged[p]["length"] == self.set_length(p)

    def lengthenings(self) -> list:
        """The runs of lengthened replica sets still to be continued."""
        sets = sorted((p for p in self.rows if p.variant == "map" and p.name in self.lengths),
                      key=lambda p: (p.zeta, p.theta))
        return [Lengthening(q, self.set_length(p)) for p in sets for q in self.short_members(p)
                if q in self.rows]

    def lengthened(self, item: Lengthening, row: dict):
        """Records a run continued to its set's length, and judges its set again."""
        entry = self.extended.setdefault(item.point.name, {"verdict": self.rows[item.point]["verdict"]})
        entry["duration"] = item.duration
        self.keep("extended")
        self.rows[item.point] = row
        self.judge(Point(item.point.zeta, item.point.theta))

    def wanted(self) -> list:
        """The points to run next: the replicas and the wider cell first (long runs that
        wait on a finished map), then one map point of each ζ in turn."""
        want = self.lengthenings()
        for z in self.mode.zetas:
            if self.map_complete(z) and len(self.mode.seeds) > 1:
                want += [q for p in replicated_points(self, z) for q in self.replica_points(p)]
        steady = finite_size_point(self) if self.mode.finite_size else None
        if steady is not None:
            want.append(Point(steady.zeta, steady.theta, "wide"))
        per_zeta = [[Point(z, t) for t in map_wanted(self.mode, z, self.verdicts(z))]
                    for z in self.mode.zetas]
        for k in range(max(map(len, per_zeta), default=0)):
            want += [points[k] for points in per_zeta if k < len(points)]
        return [p for p in want if isinstance(p, Lengthening) or p not in self.rows]

    def load(self):
        """Every finished point in the work folder (angles an earlier plan asked for count
        too: they are runs of the same scenes)."""
        for folder in sorted((self.mode.work / "points").glob("zeta-*_theta-*_*")):
            m = re.match(r"zeta-([\d.]+)_theta-([\d.]+)_(map|wide|seed-\d+)$", folder.name)
            row = read_row(folder) if m else None
            if m and float(m[1]) in self.mode.zetas and finished(row):
                self.rows[Point(float(m[1]), float(m[2]), m[3])] = row
        for p in [p for p in self.rows if p.variant == "map"]:
            self.judge(p)

    def run(self):
        self.load()
        threads = 1 if self.jobs > 1 else os.cpu_count() or 1
        with ThreadPoolExecutor(self.jobs) as pool:
            running = {}
            while True:
                for p in self.wanted():
                    if len(running) >= self.jobs:
                        break
                    if p in running.values():
                        continue
                    if isinstance(p, Lengthening):
                        running[pool.submit(lengthen_run, self.mode, p.point, p.duration)] = p
                    else:
                        running[pool.submit(run_point, self.mode, p, threads, self.duration_of(p))] = p
                if not running:
                    break
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    p = running.pop(fut)
                    if isinstance(p, Lengthening):
                        self.lengthened(p, fut.result())
                        self.progress(p.point, len(running), continued=True)
                        mapped = Point(p.point.zeta, p.point.theta)
                        if mapped in self.judged and self.judged[mapped]["length"] == p.duration:
                            self.progress(mapped, len(running))
                        continue
                    self.rows[p] = fut.result()
                    self.progress(p, len(running))
                    mapped = Point(p.zeta, p.theta)
                    if p.variant.startswith("seed-") and mapped in self.rows:
                        self.judge(mapped)
                        if mapped in self.judged:
                            self.progress(mapped, len(running))

    def duration_of(self, p: Point) -> float | None:
        """How long a replica runs: the mode's longest run (None for map and wide runs)."""
        return self.mode.run["max_duration"] if p.variant.startswith("seed-") else None

    def progress(self, p: Point, running: int, continued: bool = False):
        """One line on a finished run (`continued`: its own row, lengthened) or judged set."""
        r = self.rows[p] if continued else self.row(p)
        vx = r.get("vx_over_sqrt_gd") or "-"
        what = f"{p.name} continued" if continued else p.name
        print(f"study: {what}: {r['verdict']} (t = {float(r['end_time']):.1f}, "
              f"v_x/sqrt(gd) {vx[:6]}, {float(r['wall_s'] or 0):.0f} s) | {len(self.rows)} done, "
              f"{running} still running, {elapsed(time.monotonic() - self.started)} elapsed",
              file=sys.stderr, flush=True)


def steady_angles(study: Study, zeta: float) -> list:
    return sorted(t for t, v in study.verdicts(zeta).items() if v == "steady")


def replicated_points(study: Study, zeta: float) -> list:
    """The map points of ζ that get replicas: the flowing angles (neither arrested nor
    accelerating by their own run), those steady by their own run first, then the ones
    nearest the middle of the flowing range, at most `replica_angles` of them. (Near the
    arrest edge a layer started at the scene's Bagnold profile decelerates for tens of time
    units: ζ = 1.3 at 28° was still relaxing at 100, three seeds together.) Chosen from the
    map runs' first verdicts, so the choice does not move as replicas finish, and angles
    whose seeds have started come first, so it does not move as the map grows; where the
    mode asks for `min_steady` steady angles and the sets chosen, all decided, hold fewer,
    the next angle in that order gets seeds too, up to the mode's `max_replica_sets`."""
    own = {p.theta: study.own_verdict(p) for p in study.rows if p.zeta == zeta and p.variant == "map"}
    flowing = sorted(t for t, v in own.items() if flowing_slow(v))
    if not flowing:
        return []
    centre = (flowing[0] + flowing[-1]) / 2
    # Angles whose seeds have started keep their place: the middle moves as the map gains
    # angles, and a set once begun is finished rather than replaced.
    order = sorted(flowing, key=lambda t: (not seeds_started(study, Point(zeta, t)), own[t] != "steady",
                                           abs(t - centre), t))
    most = min(len(order), study.mode.max_replica_sets or len(order))
    n = min(study.mode.replica_angles or len(flowing), most)
    # One more in that order while the sets chosen are all decided and fewer than the
    # mode's `min_steady` of them are steady together.
    while n < most:
        sets = [Point(zeta, t) for t in order[:n]]
        if not all(study.decided(q) for q in sets) or sum(
                study.row(q)["verdict"] == "steady" for q in sets) >= study.mode.min_steady:
            break
        n += 1
    return [Point(zeta, t) for t in sorted(order[:n])]


def seeds_started(study: Study, p: Point) -> bool:
    """Whether any replica of map point `p` has been started (its sweep folder exists)."""
    return any((study.mode.work / "points" / q.name).exists() for q in study.replica_points(p))


def finite_size_point(study: Study) -> Point | None:
    """The map point checked in a wider cell: ζ = 1.5's analysed angle, once its map is
    complete."""
    zeta = 1.5 if 1.5 in study.mode.zetas else study.mode.zetas[0]
    return analysis_point(study, zeta) if study.map_complete(zeta) else None


def analysis_point(study: Study, zeta: float) -> Point | None:
    """The steady map point of ζ analysed for Fig. 2/3: the steady angle nearest the middle
    of ζ's steady angles (the lower one of two equally near)."""
    s = steady_angles(study, zeta)
    if not s:
        return None
    centre = (s[0] + s[-1]) / 2
    return Point(zeta, min(s, key=lambda t: (abs(t - centre), t)))


# ------------------------------------------------------------------------------------------
# Coarse-graining of the finished map


@dataclass
class Analysed:
    """One ζ's analysed steady run: its angle, d, and every (mass, velocity) analysis."""

    theta: float
    d: float
    ways: dict  # (mass, kinetic) → study_cg.KineticAnalysis

    @property
    def main(self) -> study_cg.KineticAnalysis:
        return self.ways[("segment", "steady")]


def analyse(study: Study) -> dict:
    """ζ → Analysed, for every ζ with a steady angle."""
    mode, out = study.mode, {}
    for z in mode.zetas if mode.kinetic else ():
        p = analysis_point(study, z)
        if p is None:
            continue
        d = diameter(mode, z)
        files, window = averaged_runs(study, p)
        widths = [f * d for f in mode.w_over_d]
        folder = mode.work / "cg" / p.name
        ways = (study_cg.analyses_of(files, folder, widths, mode.blocks, window) if z in BOTH_WAYS_ZETAS
                else {("segment", "steady"): study_cg.kinetic_analysis(files, folder, widths, mode.blocks,
                                                                      window=window)})
        if ("point", "steady") not in ways:
            ways[("point", "steady")] = study_cg.kinetic_analysis(files, folder, widths, mode.blocks, "point",
                                                                 window=window)
        out[z] = Analysed(p.theta, d, ways)
        print(f"study: coarse-grained {p.name}", file=sys.stderr, flush=True)
    return out


def averaged_runs(study: Study, p: Point) -> tuple:
    """The files and time window a steady map point is averaged over: its replicas over
    their common stretch, or (without replicas) its own run over its averaging window
    (None: chute-cg's default, the recorded one)."""
    if p in study.judged:
        return study.replica_files(p, parts=True), tuple(study.judged[p]["stretch"])
    return point_files(study.mode, p), None


def layerings(study: Study) -> dict:
    """Point → study_cg.Layering of every steady map point (w = d/20, segment mass)."""
    mode, out = study.mode, {}
    for p in study.rows:
        if p.variant != "map" or study.row(p)["verdict"] != "steady":
            continue
        d = diameter(mode, p.zeta)
        folder = mode.work / "cg" / "layering" / p.name
        files, window = averaged_runs(study, p)
        study_cg.cg_profile(files, folder, [d / 20], "segment", window=window, plots=False, direct=False)
        out[p] = study_cg.layering(study_cg.read_profiles(folder), d)
    return out


def seed_rows(study: Study) -> dict:
    """ζ → {seed: row} of each analysed angle's replicas over their common stretch."""
    out = {}
    for z in study.mode.zetas:
        p = analysis_point(study, z)
        if p is not None and p in study.judged:
            out[z] = study_cg.member_rows(study.judged[p])
    return out


def plateau_histories(study: Study) -> dict:
    """Point → (d, its seeds' histories) of every angle whose seeds are steady together: the
    evidence that each has stopped changing (study_cg.plateau_history)."""
    return {p: (diameter(study.mode, p.zeta), study_cg.plateau_history(j["judge"]))
            for p, j in sorted(study.judged.items(), key=lambda kv: (kv[0].zeta, kv[0].theta))
            if j["judge"]["regime"] == "Steady"}


def finite_rows(study: Study) -> dict:
    p = finite_size_point(study) if study.mode.finite_size else None
    if p is None:
        return {}
    rows = {f"base cell, seeds {', '.join(map(str, study.mode.seeds))}": study.row(p)}
    q = Point(p.zeta, p.theta, "wide")
    if q in study.rows:
        rows["cell 1.5× wider, seed 1"] = study.rows[q]
    return rows


# ------------------------------------------------------------------------------------------
# Entry points


def run_study(args) -> int:
    import study_report

    mode = make_mode(args)
    for exe in (SIM, study_cg.CG):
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
            study.load()
        else:
            study.run()
        results = study_report.Results(study, analyse(study), layerings(study), seed_rows(study),
                                       finite_rows(study), plateau_histories(study))
    except KeyboardInterrupt:
        ledger.close()
        print("study: interrupted; the same command continues where this stopped", file=sys.stderr)
        return 130
    ledger.close()
    command = "scripts/study" + "".join(f" --{m}" for m, on in (("quick", args.quick), ("gpu", args.gpu),
                                                                 ("upper-edge", args.upper_edge)) if on)
    if mode.name == "upper-edge":
        full = argparse.Namespace(**{**vars(args), "upper_edge": False, "zetas": [1.01], "angles": None,
                                     "work": args.reference, "scene_dir": None})
        reference = Study(make_mode(full), jobs)
        reference.load()
        path = study_report.write_upper_edge(results, reference, ledger, command)
    else:
        path = study_report.write_report(results, ledger, command)
    print(f"study: wrote {path} ({ledger.machine_text()})", file=sys.stderr)
    return 0


def kinetic_spread(args) -> int:
    """The spread of the bulk σ^k_xx and T^k_xx across the given widths for one run, as JSON."""
    import json

    a = study_cg.kinetic_analysis([Path(f) for f in args.files], Path(args.out), args.w, args.blocks)
    top = len(a.widths) - 1
    report = {"widths": a.widths, "bulk": a.bulk, "window": a.window, "frames": a.frames}
    for col in ("sigma_k_xx", "T_k_xx", "sigma_k_zz"):
        v, e = a.spread(col, top)
        report[col] = {"bulk": a.whole[col], "spread": v, "spread_error": e,
                       "value_error": a.value_error(col, top)}
    print(json.dumps(report, indent=1))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")
    parser.add_argument("--quick", action="store_true",
                        help="ζ = 1.5 only, 4° steps, seeds at one angle (about 13 min on 2 free cores)")
    parser.add_argument("--gpu", action="store_true", help="paper-size scenes/table1 on the GPU engine")
    parser.add_argument("--upper-edge", action="store_true",
                        help="the near-sphere upper edge at two more depths (about 2 hours on 2 cores); writes docs/study-upper-edge.md")
    parser.add_argument("--reference", default=str(ROOT / "out" / "study"),
                        help="with --upper-edge: the full study's work folder, whose ζ = 1.01 runs are the shallow layer (default out/study)")
    parser.add_argument("--jobs", type=int, help="runs at a time (default: the CPU count)")
    parser.add_argument("--work", help="work folder (default out/study, out/study-quick, out/study-gpu)")
    parser.add_argument("--docs", help="folder of study.md (default docs/, for --quick the work folder's report/)")
    floats = lambda s: [float(x) for x in s.split(",")]  # noqa: E731
    parser.add_argument("--zetas", type=floats, help="only these ζ of the mode, e.g. 1.01,3.0")
    parser.add_argument("--scene-dir", help="folder of the scenes zeta-Z.toml (default: the mode's, scenes/reduced)")
    parser.add_argument("--angles", type=floats,
                        help="run these angles for every ζ instead of the search (e.g. 27,28,29,30,31)")
    parser.add_argument("--max-duration", type=float,
                        help="longest run in the scenes' time unit T = √(L/g) = 2.83 √(l/g), and the length of every replica (default 160; --quick 100, --gpu 300)")
    parser.add_argument("--longest-replica", type=float,
                        help="seeds judged relaxing or undetermined together are continued by half the run length at a time up to this many T (default 240, --quick and --gpu never; 0: never)")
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
    if sum((args.quick, args.gpu, args.upper_edge)) > 1:
        parser.error("--quick, --gpu and --upper-edge exclude each other")
    return run_study(args)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.exit(main())
