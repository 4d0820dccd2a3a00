#!/usr/bin/env python3
"""The cross-check of chute against LAMMPS on one sphere chute: both codes run the same
scene from the same state, and the same estimators read both.

    python3 scripts/compare_lammps.py [SCENE] [--theta DEG ...] [--seeds S ...]
                                      [--duration T] [--window T0 T1] [--work DIR]
    python3 scripts/compare_lammps.py --check [SCENE] [--duration T] [--work DIR]

(`bash scripts/compare-lammps ...` installs LAMMPS and Open MPI where missing, then runs
this.) SCENE is a chute scene of spheres (default scenes/spheres-24.toml; with --check
scenes/lammps-check.toml). For every angle and seed, in WORK/theta-A/seed-S/:

1. the scene variant (`scene.toml`: the angle, the seed, the duration, run for the
   duration on the CPU engine) and a one-step chute run of it (`init.mcap`) with a checkpoint after step 1:
   the exact f64 state (positions, velocities, angular velocities) of the inserted layer,
   one step of free fall after insertion, and proof that nothing touches yet (no
   tangential spring, which LAMMPS could not be given). The base spheres are read in f64
   from the cache file of that run's own cache folder (the file's header stores them in
   f32) and checked against the header;
2. the chute run of the variant (`chute.mcap`, 2 threads);
3. the same scene as a LAMMPS input (`lammps/in.chute`, `lammps/data.chute`), started at
   step 1 from the state of 1., run to chute's last step on 2 MPI processes; its thermo
   (⟨v_x⟩, translational and rotational KE) at chute's energy steps and its dump
   (positions, velocities, angular velocities) at chute's particle-frame steps are kept
   as `lammps/lammps.npz`.

A finished run is skipped on a rerun (chute: `chute.json` says completed; LAMMPS:
`lammps/lammps.npz` exists), so a long comparison can span sessions; an unfinished one is
started again.

The report (WORK/report.md, figures WORK/theta-A-*.png): per angle, ⟨v_x⟩/√(g d), bulk φ
(flow_stats.py's estimator: the middle half of the particles over the slab they fill) and
the translational and rotational KE per unit mass, each code's mean over the window
(default: the last third of the run) with its error — over several seeds the standard
error of the seed means, for one seed the block-mean error of the run (blocks of 5
correlation times) — and their difference in units of the combined error; the φ(y) and
v_x(y) profiles of both codes binned from the particle frames by one estimator (`profiles`).

--check: runs the small scene and its frictionless twin (μ = 0) for 1.2 √(d/g) (or
--duration) and compares the two codes frame by frame: per-sphere position differences,
⟨v_x⟩ and the KE. Frictionless, they compute one law and must agree to round-off; with
friction they differ by the two known differences of the contact law (docs/sim.md, "The
LAMMPS cross-check"), which chaos amplifies. The check fails (exit 1) when a difference
exceeds its tolerance (CHECK_TOLERANCE below). Writes WORK/check.md and
WORK/check-divergence.png; the runs are in WORK/frictionless/ and WORK/frictional/.

Programs: chute-sim from $CHUTE_SIM (default: this checkout's target/release/chute-sim),
LAMMPS as `lmp` under `mpirun` (override with $LAMMPS_MPIRUN, e.g. "mpirun -np 4").
"""

import argparse
import glob
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np

SCRIPTS = Path(__file__).resolve().parent
ROOT = SCRIPTS.parent
sys.path.insert(0, str(SCRIPTS))
import flow_stats  # noqa: E402
import read_trajectory  # noqa: E402

SIM = Path(os.environ.get("CHUTE_SIM", ROOT / "target" / "release" / "chute-sim"))
MPIRUN = shlex.split(os.environ.get("LAMMPS_MPIRUN", "mpirun --allow-run-as-root --oversubscribe -np 2"))
THREADS = "2"

# --check runs 1.2 √(d/g): on scenes/lammps-check.toml the layer falls freely until 0.45,
# its lowest spheres collide with each other from then on, and from about 0.97 they land on
# the base sliding at about 0.6 √(g d).
CHECK_DURATION = 1.2
# Its tolerances (positions in d, ⟨v_x⟩ in √(g d), the KE relative), measured on that scene
# (docs/sim.md, "The LAMMPS cross-check"). Frictionless, the two codes compute one law and
# agree to round-off: KE and ⟨v_x⟩ within 3e-15 over the check (round-off grown by chaos
# passes 1e-10 only after 2.3 √(d/g)), positions within the f32 resolution of chute's
# frames, which is the position tolerance there. With friction they differ by the contact
# law's lever arm (chute: r − δ/2, to the middle of the overlap; gran/hooke/history: r) and
# the order of the spring's rotation and stretch: by at most 3.9e-4 d, 6.0e-6 √(g d) and
# 4.6e-6 of the KE over the check, while the earlier set-up's γ_t = γ_n/2 differed by
# 2.7e-2 d, 3.9e-4 √(g d) and 2.1e-4; each tolerance is near the geometric mean of the two,
# 6–9 times from each.
CHECK_TOLERANCE = {
    "frictionless": {"position": None, "mean_vx": 1e-10, "kinetic_energy": 1e-10},
    "frictional": {"position": 3e-3, "mean_vx": 5e-5, "kinetic_energy": 3e-5},
}


class CompareError(Exception):
    """A problem with the inputs or a run, said in words."""


# --- scene variants -------------------------------------------------------------------


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and not math.isfinite(v):
            raise CompareError(f"cannot write the non-finite value {v} into a scene")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise CompareError(f"cannot write a {type(v).__name__} into a scene")


def toml_text(doc, prefix=""):
    """TOML for a scene: the plain keys first, then one table per section (nested
    sections as dotted tables); scenes hold nothing else."""
    plain = [f"{k} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    out = "\n".join(plain) + ("\n" if plain else "")
    for k, v in doc.items():
        if isinstance(v, dict):
            name = f"{prefix}{k}"
            out += f"\n[{name}]\n" + toml_text(v, name + ".")
    return out


def scene_variant(scene, theta, seed, duration):
    """The scene with the angle, seed and duration set, run for a fixed length on the CPU
    engine: a run until steady would stop where chute's monitor decides, which LAMMPS cannot
    follow. Without a duration, a scene run until steady runs its `run.max_duration`."""
    doc = dict(scene)
    if theta is not None:
        doc["inclination_deg"] = float(theta)
    if seed is not None:
        doc["seed"] = int(seed)
    run = dict(doc.get("run", {}))
    if duration is None and run.get("until") == "steady":
        duration = run.get("max_duration")
    for key in ("until", "max_duration", "average_duration"):
        run.pop(key, None)
    if duration is not None:
        run.pop("steps", None)
        run["duration"] = float(duration)
    run["backend"] = "cpu"
    doc["run"] = run
    return doc


def check_spheres(scene, path):
    p = scene.get("particles", {})
    for key, sphere in (("core_length", 0.0), ("zeta", 1.0)):
        if key in p and p[key] != sphere:
            raise CompareError(f"{path}: particles.{key} = {p[key]} makes rods; LAMMPS's granular "
                               f"pair styles take spheres only ({key} = {sphere:g})")


def sim(args, log, env=None):
    """Runs chute-sim; its stderr goes to `log`; returns stdout."""
    if not SIM.exists():
        raise CompareError(f"chute-sim not found at {SIM}: build it (cargo build --release -p chute-sim) "
                           "or point CHUTE_SIM at it")
    with open(log, "a") as err:
        proc = subprocess.run([str(SIM), *map(str, args)], stdout=subprocess.PIPE, stderr=err,
                              text=True, env={**os.environ, **(env or {})})
    if proc.returncode != 0:
        raise CompareError(f"chute-sim {' '.join(map(str, args))} failed with status {proc.returncode}; "
                           f"its messages are in {log}")
    return proc.stdout


def time_step(variant_path, log):
    """Δt of a scene as `chute-sim plan` derives it (5 significant digits)."""
    plan = json.loads(sim(["plan", variant_path, "--json"], log))
    for line in plan["scene"]:
        m = re.search(r"Δt = ([0-9.eE+-]+)", line)
        if m:
            return float(m.group(1))
    raise CompareError(f"`chute-sim plan {variant_path}` printed no Δt")


# --- the shared initial state ---------------------------------------------------------


def base_f64(cache, header):
    """The base spheres in f64 from the run's cache folder, checked against the header's
    f32 copy."""
    if len(header["base_radii"]) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    files = sorted(glob.glob(str(cache / "base-*.bin")))
    if len(files) != 1:
        raise CompareError(f"{cache}: expected the one cached base of this run, found {len(files)} files")
    raw = Path(files[0]).read_bytes()
    if raw[:8] != b"CHBASE01":
        raise CompareError(f"{files[0]}: not a chute base cache (magic {raw[:8]!r})")
    n = int(np.frombuffer(raw[8:16], "<u8")[0])
    if len(raw) != 16 + 32 * n:
        raise CompareError(f"{files[0]}: {len(raw)} bytes, expected {16 + 32 * n} for {n} spheres")
    spheres = np.frombuffer(raw[16:], "<f8").reshape(n, 4)
    centres, radii = spheres[:, :3], spheres[:, 3]
    if n != len(header["base_radii"]):
        raise CompareError(f"{files[0]}: {n} spheres, the run's header {len(header['base_radii'])}")
    # f32 keeps 24 bits: a coordinate of size s is stored to s · 2⁻²⁴ (6e-8 s).
    scale = max(1.0, float(np.abs(centres).max()))
    if np.abs(centres - header["base_centres"]).max() > 1e-6 * scale or \
            np.abs(radii - header["base_radii"]).max() > 1e-6 * radii.max():
        raise CompareError(f"{files[0]}: the cached base is not the one in the run's header")
    return centres, radii


def initial_state(rundir, variant_path, dt_plan, log):
    """The state after step 1 of the chute run (f64, from a checkpoint), the base, and the
    header of that run."""
    init = rundir / "init.mcap"
    init_scene = tomllib.loads(variant_path.read_text())
    # A checkpoint interval of 1.4 Δt rounds to one step: a checkpoint after step 1.
    init_scene.setdefault("output", {})["checkpoint_interval"] = 1.4 * dt_plan
    init_path = rundir / "init.toml"
    init_path.write_text(toml_text(init_scene))
    sim(["run", init_path, "-o", init, "--force", "--steps", "1", "--quiet",
         "--cache-dir", rundir / "cache"], log)
    header = read_trajectory.read(init)["header"]
    checkpoints = list(read_trajectory.read_checkpoints(init))
    if len(checkpoints) != 1 or checkpoints[0]["step"] != 1:
        raise CompareError(f"{init}: expected one checkpoint at step 1, found steps "
                           f"{[c['step'] for c in checkpoints]}")
    state = checkpoints[0]
    if len(state["springs"]["i"]):
        raise CompareError(f"{init}: {len(state['springs']['i'])} contacts after the first step; LAMMPS "
                           "cannot be given chute's tangential springs: insert the layer higher "
                           "(insert.gap)")
    return state, base_f64(rundir / "cache", header), header


# --- LAMMPS ---------------------------------------------------------------------------


def lammps_inputs(lmpdir, header, state, base, end_step, energy_every, frame_every):
    """Writes data.chute and in.chute: the chute scene of `header` from `state` (step 1)."""
    law = header["contact_law"]
    species = header["species"]
    if len(species) != 1 or species[0]["core_length"] != 0.0:
        raise CompareError("LAMMPS's granular pair styles take one species of spheres only")
    sp = species[0]
    r, rho = sp["radius"], sp["density"]
    box = header["box_size"]
    if header["periodic"] != [True, False, True]:
        raise CompareError(f"the cell must be periodic in x and z only, not {header['periodic']}")
    if header["wall_y"] != 0.0:
        raise CompareError(f"the flat wall must lie at y = 0 (LAMMPS's wall/gran yplane 0), not {header['wall_y']}")
    centres, radii = base
    x = state["positions"]
    n, nb = len(x), len(radii)
    top = max(float(x[:, 1].max()), float(centres[:, 1].max(initial=0.0))) + 2 * r
    g = np.asarray(header["gravity"], dtype=float)
    gmag = float(np.linalg.norm(g))
    f = "%.17g"
    lines = [f"chute scene: {n} spheres and {nb} base spheres at step {state['step']}", "",
             f"{n + nb} atoms", "2 atom types", "",
             f"0 {f % box[0]} xlo xhi", f"0 {f % top} ylo yhi", f"0 {f % box[2]} zlo zhi", "",
             "Atoms # sphere", ""]
    for i in range(n):
        lines.append(f"{i + 1} 1 {f % (2 * r)} {f % rho} " + " ".join(f % c for c in x[i]))
    # The base spheres are frozen (fix freeze), so their density only enters through the
    # pair style's rule for frozen partners, m_eff = the moving sphere's mass.
    for k in range(nb):
        lines.append(f"{n + k + 1} 2 {f % (2 * radii[k])} {f % rho} " + " ".join(f % c for c in centres[k]))
    lines += ["", "Velocities", ""]
    v, w = state["velocities"], state["angular_velocities"]
    for i in range(n):
        lines.append(f"{i + 1} " + " ".join(f % c for c in (*v[i], *w[i])))
    for k in range(nb):
        lines.append(f"{n + k + 1} 0 0 0 0 0 0")
    (lmpdir / "data.chute").write_text("\n".join(lines) + "\n")

    # model.md §3 in gran/hooke/history: F_n = k_n δ − m_eff γ_n v_n and the tangential
    # spring −k_t ξ − m_eff γ_t v_t capped at μ|F_n|, m_eff = m_i m_j/(m_i + m_j), or the
    # moving sphere's mass against a frozen one (fix freeze) and against the wall. k_t and
    # γ_t are given explicitly: NULL would mean γ_t = γ_n/2. dampflag 1 keeps the
    # tangential dashpot.
    law_args = " ".join(f % law[k] for k in ("k_n", "k_t", "gamma_n", "gamma_t", "mu")) + " 1"
    skin = 0.1 * 2 * r
    text = f"""# chute scene as LAMMPS input, written by scripts/compare_lammps.py
units           lj
atom_style      sphere
dimension       3
boundary        p fm p
newton          off
comm_modify     vel yes
read_data       data.chute
reset_timestep  {state['step']}
group           flow type 1
group           base type 2
neighbor        {f % skin} bin
neigh_modify    delay 0 every 1 check yes exclude type 2 2
pair_style      gran/hooke/history {law_args}
pair_coeff      * *
fix             wall flow wall/gran hooke/history {law_args} yplane 0.0 NULL
fix             frozen base freeze
fix             integrate flow nve/sphere
fix             gravity flow gravity {f % gmag} vector {" ".join(f % (c / gmag) for c in g)}
timestep        {f % header['dt']}
compute         vx flow reduce ave vx
compute         ket flow ke
compute         ker flow erotate/sphere
thermo_style    custom step c_vx c_ket c_ker
# lj units divide extensive thermo values by the atom count unless told not to.
thermo_modify   norm no format float %.17g
thermo          {energy_every}
dump            frames flow custom {frame_every} dump.chute id x y z vx vy vz omegax omegay omegaz
dump_modify     frames sort id format float %.17g
run             {end_step - state['step']}
"""
    (lmpdir / "in.chute").write_text(text)


def parse_thermo(log):
    rows = []
    reading = False
    for line in log.read_text().splitlines():
        if line.split()[:4] == ["Step", "c_vx", "c_ket", "c_ker"]:
            reading = True
            continue
        if reading:
            if line.startswith("Loop time"):
                reading = False
                continue
            parts = line.split()
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                continue
    if not rows:
        raise CompareError(f"{log}: no thermo rows")
    return np.array(rows)


def parse_dump(path, n):
    steps, frames = [], []
    with open(path) as fh:
        lines = fh.read().splitlines()
    k = 0
    while k < len(lines):
        if lines[k] != "ITEM: TIMESTEP":
            raise CompareError(f"{path}: line {k + 1} is {lines[k]!r}, expected ITEM: TIMESTEP")
        step = int(lines[k + 1])
        count = int(lines[k + 3])
        if count != n:
            raise CompareError(f"{path}: {count} atoms at step {step}, expected {n}")
        rows = np.array([line.split() for line in lines[k + 9:k + 9 + count]], dtype=float)
        if not np.array_equal(rows[:, 0], np.arange(1, n + 1)):
            raise CompareError(f"{path}: the atoms of step {step} are not sorted by id")
        steps.append(step)
        frames.append(rows[:, 1:])
        k += 9 + count
    return np.array(steps, dtype=np.int64), np.array(frames).reshape(len(steps), n, 9)


def run_lammps(rundir, header, state, base, chute):
    """Runs LAMMPS to chute's last step; keeps lammps/lammps.npz."""
    lmpdir = rundir / "lammps"
    npz = lmpdir / "lammps.npz"
    if npz.exists():
        return
    shutil.rmtree(lmpdir, ignore_errors=True)
    lmpdir.mkdir(parents=True)
    if chute["run_end"] is None or chute["run_end"]["reason"] != "Completed":
        raise CompareError(f"{rundir / 'chute.mcap'}: the chute run did not complete")
    if len(chute["energy"]["steps"]) < 2:
        raise CompareError(f"{rundir / 'chute.mcap'}: fewer than two energy samples; the run is "
                           "shorter than output.energy_interval")
    end_step = int(chute["run_end"]["step"])
    energy_every = int(np.diff(chute["energy"]["steps"][:2])[0])
    frame_every = int(header["particle_interval"])
    lammps_inputs(lmpdir, header, state, base, end_step, energy_every, frame_every)
    cmd = [*MPIRUN, "lmp", "-in", "in.chute", "-log", "log.lammps", "-screen", "none"]
    start = time.time()
    proc = subprocess.run(cmd, cwd=lmpdir, env={**os.environ, "OMP_NUM_THREADS": "1"},
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.time() - start
    if proc.returncode != 0:
        tail = (lmpdir / "log.lammps").read_text().splitlines()[-5:] if (lmpdir / "log.lammps").exists() else []
        raise CompareError(f"LAMMPS failed in {lmpdir} (status {proc.returncode}): "
                           + "\n".join(tail + proc.stdout.splitlines()[-5:]))
    thermo = parse_thermo(lmpdir / "log.lammps")
    n = len(state["positions"])
    steps, frames = parse_dump(lmpdir / "dump.chute", n)
    np.savez_compressed(npz.with_suffix(".tmp.npz"), thermo_steps=thermo[:, 0].astype(np.int64),
                        mean_vx=thermo[:, 1], ke_trans=thermo[:, 2], ke_rot=thermo[:, 3],
                        frame_steps=steps, positions=frames[:, :, 0:3], velocities=frames[:, :, 3:6],
                        angular_velocities=frames[:, :, 6:9], wall_seconds=wall)
    os.replace(npz.with_suffix(".tmp.npz"), npz)
    (lmpdir / "dump.chute").unlink()


# --- one run of both codes ------------------------------------------------------------


def run_pair(scene, scene_path, theta, seed, duration, work):
    """Both codes on one (angle, seed); returns the run folder."""
    rundir = work / f"theta-{theta:g}" / f"seed-{seed}"
    rundir.mkdir(parents=True, exist_ok=True)
    log = rundir / "chute.log"
    variant = scene_variant(scene, theta, seed, duration)
    variant_path = rundir / "scene.toml"
    text = f"# {scene_path} with the angle, seed and duration of this run (compare_lammps.py)\n" + toml_text(variant)
    if variant_path.exists() and tomllib.loads(variant_path.read_text()) != variant:
        raise CompareError(f"{variant_path} holds another scene than this command asks for; "
                           "give another --work folder or remove it")
    variant_path.write_text(text)
    summary = rundir / "chute.json"
    done = summary.exists() and json.loads(summary.read_text()).get("reason") == "completed"
    dt_plan = time_step(variant_path, log)
    state, base, header = initial_state(rundir, variant_path, dt_plan, log)
    if not done:
        print(f"  chute: {rundir}", flush=True)
        out = sim(["run", variant_path, "-o", rundir / "chute.mcap", "--force", "--quiet", "--json",
                   "--cache-dir", rundir / "cache"], log, env={"RAYON_NUM_THREADS": THREADS})
        summary.write_text(out)
    chute = read_trajectory.read(rundir / "chute.mcap")
    if chute["header"]["base_centres"].tobytes() != header["base_centres"].tobytes():
        raise CompareError(f"{rundir}: the chute run's base differs from its one-step start's")
    if not (rundir / "lammps" / "lammps.npz").exists():
        print(f"  LAMMPS: {rundir}", flush=True)
    run_lammps(rundir, header, state, base, chute)
    return rundir


# --- estimators, the same for both codes ----------------------------------------------


def load_pair(rundir):
    """Both codes' series and frames on chute's steps, in chute's units."""
    chute = read_trajectory.read(rundir / "chute.mcap")
    lmp = np.load(rundir / "lammps" / "lammps.npz")
    h = chute["header"]
    e = chute["energy"]
    # Both sample the same steps (multiples of the energy interval); LAMMPS starts at step 1.
    csteps = np.asarray(e["steps"], dtype=np.int64)
    index = {s: k for k, s in enumerate(lmp["thermo_steps"])}
    common = [s for s in csteps if s in index]
    ci = [k for k, s in enumerate(csteps) if s in index]
    li = [index[s] for s in common]
    fsteps = np.asarray(chute["steps"], dtype=np.int64)
    findex = {s: k for k, s in enumerate(lmp["frame_steps"])}
    fc = [k for k, s in enumerate(fsteps) if s in findex]
    fl = [findex[s] for s in fsteps[fc]]
    dt = h["dt"]
    return {
        "header": h,
        "times": np.array(common) * dt,
        "frame_times": fsteps[fc] * dt,
        "chute": {"mean_vx": np.asarray(e["mean_velocity_x"])[ci], "ke_trans": np.asarray(e["translational"])[ci],
                  "ke_rot": np.asarray(e["rotational"])[ci], "positions": chute["positions"][fc].astype(np.float64),
                  "velocities": chute["velocities"][fc].astype(np.float64)},
        "lammps": {"mean_vx": lmp["mean_vx"][li], "ke_trans": lmp["ke_trans"][li], "ke_rot": lmp["ke_rot"][li],
                   "positions": lmp["positions"][fl], "velocities": lmp["velocities"][fl]},
        "lammps_seconds": float(lmp["wall_seconds"]),
    }


def units(h):
    sp = h["species"][0]
    d = 2 * sp["radius"]
    g = float(np.linalg.norm(h["gravity"]))
    return d, g, sp


def slice_volumes(y, r, edges):
    """Volume of each sphere (centre height y, radius r) inside each bin [edges[k],
    edges[k+1]): π ∫ (r² − u²) du over the part of the sphere in the bin."""
    lo = np.clip(edges[None, :-1] - y[:, None], -r, r)
    hi = np.clip(edges[None, 1:] - y[:, None], -r, r)
    cap = lambda u: r * r * u - u**3 / 3.0
    return np.pi * (cap(hi) - cap(lo))


def profiles(positions, velocities, r, area, edges):
    """φ(y) and v_x(y) of each frame: the spheres' volume in each slab over the slab's
    volume, and their volume-weighted mean v_x (the slab's mass-weighted velocity)."""
    dy = np.diff(edges)
    phi, vx = [], []
    for x, v in zip(positions, velocities):
        vol = slice_volumes(x[:, 1], r, edges)
        total = vol.sum(axis=0)
        phi.append(total / (area * dy))
        with np.errstate(invalid="ignore", divide="ignore"):
            vx.append(np.where(total > 0, (vol * v[:, 0:1]).sum(axis=0) / total, np.nan))
    return np.array(phi), np.array(vx)


def window_mean(times, values, t0, t1):
    """Mean over [t0, t1] with its block error (blocks of 5 correlation times, at least 4
    blocks); returns (mean, error, blocks, block length, correlation time)."""
    # A constant series (no rotation yet, a layer in free fall) has no correlation time.
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = flow_stats.correlation_time(times, values, t0, t1 + 1e-9)
    span = t1 - t0
    block = 5 * tau if math.isfinite(tau) and tau > 0 else span / 4
    block = min(block, span / 4)
    mean, err, blocks = flow_stats.block_mean(times, values, t0, t1 + 1e-9, block)
    return mean, err, blocks, block, tau


# --- the comparison report --------------------------------------------------------------


NAMES = {"chute": "chute", "lammps": "LAMMPS"}
# Profile slabs with a smaller solid fraction are left out of the profiles' z.
SPARSE = 0.05
QUANTITIES = [("mean_vx", "⟨v_x⟩ / √(g d)"), ("phi", "bulk φ"), ("ke_trans", "KE_trans / (M g d)"),
              ("ke_rot", "KE_rot / (M g d)")]


def run_means(pair, t0, t1):
    """Each code's window means of the four quantities (with block errors)."""
    h = pair["header"]
    d, g, sp = units(h)
    n = pair["chute"]["positions"].shape[1]
    mass = n * sp["mass"]
    box = h["box_size"]
    volume = 4.0 / 3.0 * np.pi * sp["radius"] ** 3
    out = {}
    for code in ("chute", "lammps"):
        c = pair[code]
        series = {"mean_vx": (pair["times"], c["mean_vx"] / math.sqrt(g * d)),
                  "ke_trans": (pair["times"], c["ke_trans"] / (mass * g * d)),
                  "ke_rot": (pair["times"], c["ke_rot"] / (mass * g * d)),
                  "phi": (pair["frame_times"], np.array([flow_stats.bulk_phi(f, box[0] * box[2], volume)
                                                         for f in c["positions"]]))}
        out[code] = {q: window_mean(*series[q], t0, t1) for q in series}
        out[code]["series"] = series
    return out


def ensemble(values, errors):
    """Mean over seeds with the standard error of the seed means; one seed: its block error."""
    values = np.asarray(values)
    if len(values) > 1:
        return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))
    return float(values[0]), float(errors[0])


def fmt(x, e):
    """x ± e to the error's second digit (at most 6 decimals: smaller errors are noted)."""
    if not math.isfinite(e) or e == 0:
        return f"{x:.4f}"
    digits = max(0, 1 - int(math.floor(math.log10(e))))
    if digits > 6:
        return f"{x:.6f} ± {e:.0e}"
    return f"{x:.{digits}f} ± {e:.{digits}f}"


def report(work, scene_path, thetas, seeds, window, bin_width):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [f"# chute against LAMMPS: {scene_path}", "",
             f"Written by `scripts/compare-lammps` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. "
             f"Seeds {', '.join(map(str, seeds))}; chute-sim {SIM}; LAMMPS `gran/hooke/history` on "
             f"{' '.join(MPIRUN)} processes. Errors: over several seeds the standard error of the "
             "seed means; of one seed the block-mean error of the run (blocks of 5 correlation "
             "times, at least 4 blocks). z is the difference chute − LAMMPS over the combined error; "
             "with n seeds each error has n − 1 degrees of freedom, so |z| up to about 4.3 (n = 2), "
             "2.8 (n = 3), 2.4 (n = 4), 2.2 (n = 6) is within chance (95 %, Student's t with "
             "2(n − 1) degrees of freedom); for one seed the blocks decide.", ""]
    for theta in thetas:
        pairs = [load_pair(work / f"theta-{theta:g}" / f"seed-{s}") for s in seeds]
        h = pairs[0]["header"]
        d, g, sp = units(h)
        end = min(p["times"][-1] for p in pairs)
        t0, t1 = (window if window else (end * 2 / 3, end))
        for s, p in zip(seeds, pairs):
            frames = np.sum((p["frame_times"] >= t0) & (p["frame_times"] <= t1 + 1e-9))
            if frames < 4:
                raise CompareError(f"θ = {theta:g}°, seed {s}: {frames} particle frames in the window "
                                   f"t = {t0:g}–{t1:g}, the profiles and bulk φ need at least 4 "
                                   "(a longer run, a wider --window or a shorter output.particle_interval)")
        means = [run_means(p, t0, t1) for p in pairs]
        lines += [f"## θ = {theta:g}°", "",
                  f"{len(h['particle_species'])} spheres of d = {d:g}, {len(h['base_radii'])} base spheres, "
                  f"cell {h['box_size'][0]:g} × {h['box_size'][2]:g}, Δt = {h['dt']:.6g}; window "
                  f"t = {t0:.1f}–{t1:.1f} (times in the scene's unit, in which √(d/g) = {math.sqrt(d / g):.4g}); "
                  f"runs to t = {end:.1f}.", "",
                  "| quantity | chute | LAMMPS | z | per seed (chute / LAMMPS) |", "|---|---|---|---|---|"]
        for q, label in QUANTITIES:
            row = []
            for code in ("chute", "lammps"):
                row.append(ensemble([m[code][q][0] for m in means], [m[code][q][1] for m in means]))
            (c, ce), (l, le) = row
            z = (c - l) / math.hypot(ce, le) if math.hypot(ce, le) > 0 else float("nan")
            seeds_text = "; ".join(f"{m['chute'][q][0]:.4f} / {m['lammps'][q][0]:.4f}" for m in means)
            lines.append(f"| {label} | {fmt(c, ce)} | {fmt(l, le)} | {z:+.1f} | {seeds_text} |")
        taus = [m[code]["mean_vx"][4] for m in means for code in ("chute", "lammps")]
        walls = []
        for s, p in zip(seeds, pairs):
            chute_json = json.loads((work / f"theta-{theta:g}" / f"seed-{s}" / "chute.json").read_text())
            walls.append(f"seed {s}: {chute_json['wall_seconds']:.0f} s / {p['lammps_seconds']:.0f} s")
        lines += ["", f"Correlation times of ⟨v_x⟩ in the window, in √(d/g): "
                  f"{', '.join(f'{t / math.sqrt(d / g):.2g}' for t in taus)} (chute, LAMMPS for each seed in "
                  f"turn). Wall times (chute / LAMMPS): {'; '.join(walls)}.", ""]

        # Series: both codes, every seed.
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        tau = math.sqrt(d / g)
        for k, (p, m) in enumerate(zip(pairs, means)):
            for code, style in (("chute", "-"), ("lammps", "--")):
                s = m[code]["series"]
                axes[0].plot(s["mean_vx"][0] / tau, s["mean_vx"][1], style, color=f"C{k}", lw=1,
                             label=f"{NAMES[code]}, seed {seeds[k]}")
                axes[1].plot(s["ke_trans"][0] / tau, s["ke_trans"][1] + s["ke_rot"][1], style, color=f"C{k}", lw=1)
        for ax in axes:
            ax.axvspan(t0 / tau, t1 / tau, color="0.9")
            ax.set_xlabel("t / √(d/g)")
        axes[0].set_ylabel("⟨v_x⟩ / √(g d)")
        axes[1].set_ylabel("KE (translational + rotational) / (M g d)")
        axes[0].legend(fontsize=7)
        fig.suptitle(f"θ = {theta:g}°: chute (solid) and LAMMPS (dashed); grey: the window")
        fig.tight_layout()
        series_png = work / f"theta-{theta:g}-series.png"
        fig.savefig(series_png, dpi=110)
        plt.close(fig)

        # Profiles from the frames of the window, one estimator for both codes.
        top = max(float(p[c]["positions"][:, :, 1].max()) for p in pairs for c in ("chute", "lammps"))
        edges = np.arange(0.0, top + sp["radius"] + bin_width * d, bin_width * d)
        mid = 0.5 * (edges[1:] + edges[:-1]) / d
        area = h["box_size"][0] * h["box_size"][2]
        prof = {}
        for code in ("chute", "lammps"):
            per_seed_phi, per_seed_vx, block_phi, block_vx = [], [], [], []
            for p, m in zip(pairs, means):
                inside = (p["frame_times"] >= t0) & (p["frame_times"] <= t1 + 1e-9)
                phi, vx = profiles(p[code]["positions"][inside], p[code]["velocities"][inside],
                                   sp["radius"], area, edges)
                vx = vx / math.sqrt(g * d)
                # Empty slabs (above the surface) have no velocity: NaN, quietly.
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    per_seed_phi.append(phi.mean(axis=0))
                    per_seed_vx.append(np.nanmean(vx, axis=0))
                    # One seed: the error from 4 blocks of frames.
                    chunks = np.array_split(np.arange(len(phi)), 4)
                    block_phi.append(np.std([phi[c].mean(axis=0) for c in chunks], axis=0) / math.sqrt(3))
                    block_vx.append(np.nanstd([np.nanmean(vx[c], axis=0) for c in chunks], axis=0) / math.sqrt(3))
            if len(pairs) > 1:
                prof[code] = [(np.mean(a, axis=0), np.std(a, axis=0, ddof=1) / math.sqrt(len(a)))
                              for a in (per_seed_phi, per_seed_vx)]
            else:
                prof[code] = [(per_seed_phi[0], block_phi[0]), (per_seed_vx[0], block_vx[0])]
        fig, axes = plt.subplots(1, 3, figsize=(13, 4.5), sharey=True)
        zs = []
        for k, (name, label) in enumerate([("φ", "φ (solid fraction of the flowing spheres)"),
                                           ("v_x", "v_x / √(g d)")]):
            for code, color in (("chute", "C0"), ("lammps", "C3")):
                mean, err = prof[code][k]
                axes[k].plot(mean, mid, color=color, lw=1, label=NAMES[code])
                axes[k].fill_betweenx(mid, mean - err, mean + err, color=color, alpha=0.3, lw=0)
            (a, ae), (b, be) = prof["chute"][k], prof["lammps"][k]
            with np.errstate(invalid="ignore", divide="ignore"):
                z = (a - b) / np.hypot(ae, be)
            # Slabs that hold almost nothing (above the surface, between the base spheres)
            # have errors near zero and no meaning.
            z[(prof["chute"][0][0] < SPARSE) | (prof["lammps"][0][0] < SPARSE)] = np.nan
            zs.append(z)
            axes[2].plot(z, mid, color=f"C{k + 1}", lw=1, label=name)
            axes[k].set_xlabel(label)
        axes[2].axvline(-2, color="0.6", lw=0.8, ls=":")
        axes[2].axvline(2, color="0.6", lw=0.8, ls=":")
        axes[2].set_xlabel(f"(chute − LAMMPS) / combined error (where φ ≥ {SPARSE:g})")
        axes[0].set_ylabel("y / d")
        axes[0].legend()
        axes[2].legend()
        fig.suptitle(f"θ = {theta:g}°: profiles over t = {t0 / tau:.1f}–{t1 / tau:.1f} √(d/g), bins of "
                     f"{bin_width:g} d; bands ± 1 error")
        fig.tight_layout()
        prof_png = work / f"theta-{theta:g}-profiles.png"
        fig.savefig(prof_png, dpi=110)
        plt.close(fig)
        bulk = [p["chute"]["positions"][(p["frame_times"] >= t0) & (p["frame_times"] <= t1 + 1e-9), :, 1]
                for p in pairs]
        lo, hi = np.quantile(np.concatenate([b.ravel() for b in bulk]), [0.25, 0.75])
        inside = (mid * d >= lo) & (mid * d <= hi)
        lines += [f"![series]({series_png.name})", "",
                  f"*⟨v_x⟩(t) and the kinetic energy per unit mass of both codes; the window shaded.*", "",
                  f"![profiles]({prof_png.name})", "",
                  f"*φ(y) and v_x(y) of both codes, binned from the particle frames of the window by one "
                  f"estimator (each sphere's volume in each slab of {bin_width:g} d; v_x weighted by it), "
                  f"and their difference in units of the combined error.*", "",
                  f"In the bulk (y = {lo / d:.1f}–{hi / d:.1f} d, the middle half of the particles) the "
                  f"largest |z| is {np.nanmax(np.abs(zs[0][inside])):.1f} for φ(y) and "
                  f"{np.nanmax(np.abs(zs[1][inside])):.1f} for v_x(y) over {inside.sum()} bins.", ""]
    (work / "report.md").write_text("\n".join(lines) + "\n")
    print(f"report: {work / 'report.md'}")


# --- the fast check -------------------------------------------------------------------


def minimum_image(dx, box):
    for k in (0, 2):
        dx[..., k] -= box[k] * np.round(dx[..., k] / box[k])
    return dx


def divergence(pair_dir):
    """The differences of the two codes at each common step of one pair of runs."""
    pair = load_pair(pair_dir)
    h = pair["header"]
    d, g, sp = units(h)
    c, l = pair["chute"], pair["lammps"]
    dist = np.linalg.norm(minimum_image(c["positions"] - l["positions"], h["box_size"]), axis=2) / d
    ke_c, ke_l = c["ke_trans"] + c["ke_rot"], l["ke_trans"] + l["ke_rot"]
    contacts = read_trajectory.read(pair_dir / "chute.mcap")["contacts"]
    return {
        "header": h, "tau": math.sqrt(d / g),
        "frame_times": pair["frame_times"], "times": pair["times"],
        "position_max": dist.max(axis=1), "position_rms": np.sqrt((dist**2).mean(axis=1)),
        "mean_vx": np.abs(c["mean_vx"] - l["mean_vx"]) / math.sqrt(g * d),
        "kinetic_energy": np.abs(ke_c - ke_l) / ke_c,
        "rotational": np.abs(c["ke_rot"] - l["ke_rot"]) / ke_c,
        # Chute's frames hold f32: a coordinate x is stored to within 2⁻²⁴ |x| (half an
        # ulp), so three of them to within √3 · 2⁻²⁴ max |x|.
        "f32": math.sqrt(3) * 2.0**-24 * float(np.abs(c["positions"]).max()) / d,
        "contacts": [len(i) for i in contacts["i"]],
        "contact_times": contacts["times"],
    }


def check(work, scene, scene_path, duration):
    """Both codes from one state on the scene and on its frictionless twin; raises
    CompareError when a difference exceeds its tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    twin = {**scene, "contact": {**scene["contact"], "mu": 0.0}}
    theta, seed = float(scene["inclination_deg"]), int(scene.get("seed", 1))
    cases = []
    for name, sc in (("frictionless", twin), ("frictional", scene)):
        pair_dir = run_pair(sc, scene_path, theta, seed, duration, work / name)
        cases.append((name, divergence(pair_dir)))

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    lines = [f"# chute against LAMMPS from one state: {scene_path}", ""]
    failed = []
    for ax, (name, dv) in zip(axes, cases):
        h, tau = dv["header"], dv["tau"]
        tf, te = dv["frame_times"] / tau, dv["times"] / tau
        tolerance = dict(CHECK_TOLERANCE[name])
        if tolerance["position"] is None:
            tolerance["position"] = dv["f32"]
        floor = 1e-17
        ax.semilogy(tf, np.maximum(dv["position_max"], floor), "o-", ms=3, label="max |Δx| / d (over the spheres)")
        ax.semilogy(tf, np.maximum(dv["position_rms"], floor), "s-", ms=3, label="rms |Δx| / d")
        ax.semilogy(te, np.maximum(dv["mean_vx"], floor), "-", lw=1, label="|Δ⟨v_x⟩| / √(g d)")
        ax.semilogy(te, np.maximum(dv["kinetic_energy"], floor), "-", lw=1, label="|ΔKE| / KE")
        ax.axhline(dv["f32"], color="0.5", ls=":", lw=1, label="f32 resolution of chute's frames")
        ax.set_xlabel("t / √(d/g)")
        ax.set_title(f"{name} (μ = {h['contact_law']['mu']:g})")
        measured = {"position": float(dv["position_max"].max()), "mean_vx": float(dv["mean_vx"].max()),
                    "kinetic_energy": float(dv["kinetic_energy"].max())}
        lines += [f"## {name}: μ = {h['contact_law']['mu']:g}", "",
                  f"{len(h['particle_species'])} spheres, {len(h['base_radii'])} base spheres, Δt = {h['dt']:.6g}, "
                  f"to t = {te[-1]:.3f} √(d/g). Chute's contacts (flowing pairs, base and wall) in its frames "
                  f"at t = {', '.join(f'{t / tau:.2f}' for t in dv['contact_times'])}: "
                  f"{', '.join(map(str, dv['contacts']))}.", "",
                  "| t / √(d/g) | max \\|Δx\\|/d | rms \\|Δx\\|/d | \\|Δ⟨v_x⟩\\|/√(gd) | \\|ΔKE\\|/KE | \\|ΔKE_rot\\|/KE |",
                  "|---|---|---|---|---|---|"]
        for k, t in enumerate(tf):
            e = int(np.argmin(np.abs(te - t)))
            lines.append(f"| {t:.3f} | {dv['position_max'][k]:.2e} | {dv['position_rms'][k]:.2e} | "
                         f"{dv['mean_vx'][e]:.2e} | {dv['kinetic_energy'][e]:.2e} | {dv['rotational'][e]:.2e} |")
        lines += ["", "| largest over the run | measured | tolerance |", "|---|---|---|"]
        for key, value in measured.items():
            lines.append(f"| {key} | {value:.2e} | {tolerance[key]:.1e} |")
            ok = value <= tolerance[key]
            print(f"{name:>12} {key:>15}: {value:.2e} (tolerance {tolerance[key]:.1e}) {'ok' if ok else 'FAILED'}")
            if not ok:
                failed.append(f"{name} {key}: {value:.3e} above the tolerance {tolerance[key]:.1e}")
        lines.append("")
    axes[0].set_ylabel("difference chute − LAMMPS (dimensionless)")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"{Path(scene_path).name}: the two codes from one state")
    fig.tight_layout()
    fig.savefig(work / "check-divergence.png", dpi=110)
    plt.close(fig)
    lines += ["![divergence](check-divergence.png)", "",
              "*The differences of the two codes from one state against time, frictionless twin "
              "(left) and the scene (right); dotted: the f32 resolution of chute's particle "
              "frames, below which positions cannot be compared.*", ""]
    (work / "check.md").write_text("\n".join(lines) + "\n")
    print(f"check: {work / 'check.md'}, {work / 'check-divergence.png'}")
    if failed:
        raise CompareError("the two codes differ beyond the check's tolerance: " + "; ".join(failed))
    print("check passed")


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("scene", nargs="?", help="a chute scene of spheres")
    ap.add_argument("--theta", type=float, nargs="+", help="inclinations in degrees (default: the scene's)")
    ap.add_argument("--seeds", type=int, nargs="+", help="seeds (default: the scene's)")
    ap.add_argument("--duration", type=float, help="run length in the scene's time unit (default: the "
                    "scene's; --check: 0.5 √(d/g))")
    ap.add_argument("--window", type=float, nargs=2, metavar=("T0", "T1"),
                    help="averaging window (default: the last third of the runs)")
    ap.add_argument("--bin", type=float, default=0.25, help="profile bin width in d (default 0.25)")
    ap.add_argument("--work", type=Path, help="work folder (default out/compare-lammps, --check: "
                    "out/compare-lammps-check)")
    ap.add_argument("--check", action="store_true", help="the fast check that both codes run one scene")
    a = ap.parse_args(argv)
    try:
        scene_path = Path(a.scene) if a.scene else ROOT / "scenes" / ("lammps-check.toml" if a.check else "spheres-24.toml")
        try:
            scene = tomllib.loads(scene_path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise CompareError(f"{scene_path}: {e}")
        check_spheres(scene, scene_path)
        work = (a.work or Path("out") / ("compare-lammps-check" if a.check else "compare-lammps")).resolve()
        work.mkdir(parents=True, exist_ok=True)
        thetas = a.theta or [float(scene["inclination_deg"])]
        seeds = a.seeds or [int(scene.get("seed", 1))]
        if a.check:
            if len(thetas) > 1 or len(seeds) > 1 or a.window:
                raise CompareError("--check runs one angle and one seed, without a window")
            duration = a.duration
            if duration is None:
                duration = CHECK_DURATION * math.sqrt(2 * scene["particles"]["radius"] / scene.get("gravity", 1.0))
            scene = scene_variant(scene, thetas[0], seeds[0], None)
            check(work, scene, scene_path, duration)
            return 0
        for theta in thetas:
            for seed in seeds:
                print(f"θ = {theta:g}°, seed {seed}", flush=True)
                run_pair(scene, scene_path, theta, seed, a.duration, work)
        report(work, scene_path, thetas, seeds, a.window, a.bin)
        return 0
    except CompareError as e:
        print(f"compare-lammps: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
