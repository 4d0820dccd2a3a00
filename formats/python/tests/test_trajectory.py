"""The Python reader against the Rust side on a file chute-sim wrote: chute-sim's own summary
of the run (`run --json`) and chute-sim's reader (`info --frames --energy`); the command
line; and `pip install` of the package."""

import filecmp
import json
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import chute_formats
from chute_formats.trajectory import decode_run_end, read

PACKAGE = Path(chute_formats.__file__).resolve().parent
REPOSITORY = PACKAGE.parents[2]


def info(sim, path):
    """`chute-sim info --frames --energy` of the file: (its labelled lines, particle frame
    rows, contact frame rows, energy rows), the labelled lines as {label: the rest} (the
    summary's lines start with a label: `run`, `particles`, `ended`, `regime`, …), the rows
    as lists of floats."""
    text = subprocess.run([sim, "info", "--frames", "--energy", path], capture_output=True, text=True,
                          check=True).stdout
    lines = text.splitlines()
    sections, current, labelled = {}, None, {}
    for line in lines:
        if line.startswith("# particle frames"):
            current = sections.setdefault("particles", [])
        elif line.startswith("# contact frames"):
            current = sections.setdefault("contacts", [])
        elif line.startswith("# time"):
            current = sections.setdefault("energy", [])
        elif current is not None and line.strip():
            current.append([float(x) for x in line.split()])
        elif current is None and line[:1].isalpha():
            label, _, rest = line.partition(" ")
            labelled.setdefault(label, rest.strip())
    assert set(sections) == {"particles", "contacts", "energy"}, text
    assert {"run", "particles", "ended", "regime"} <= set(labelled), text
    return labelled, sections["particles"], sections["contacts"], sections["energy"]


def test_reader_agrees_with_what_chute_sim_says_it_wrote(simulated):
    path, summary = simulated
    t = read(path)
    h, end = t["header"], t["run_end"]
    assert h["run_id"] == summary["run_id"] and h["part"] == summary["part"]
    assert len(h["particle_species"]) == summary["particles"] == 96
    assert len(t["steps"]) == summary["particle_frames"] == 41
    assert len(t["contacts"]["steps"]) == summary["contact_frames"] == 4
    assert t["positions"].shape == t["velocities"].shape == (41, 96, 3)
    assert t["orientations"].shape == (41, 96, 4)
    assert (end["step"], end["time"]) == (summary["step"], summary["time"])
    assert end["reason"].lower() == summary["reason"]
    assert end["regime"].lower() == summary["regime"]
    assert end["regime_detail"] == summary["regime_detail"]
    # The last sample's (translational + rotational) / N: the same f64 operations on the
    # same f64 values, so equal exactly.
    e = t["energy"]
    assert (e["translational"][-1] + e["rotational"][-1]) / 96 == summary["kinetic_energy_per_particle"]
    assert t["cut_short"] is None


def test_reader_agrees_with_the_rust_reader_frame_by_frame(sim, trajectory):
    summary, frames, contacts, energy = info(sim, trajectory)
    t = read(trajectory)
    h, n = t["header"], len(t["header"]["particle_species"])
    assert summary["run"].startswith(f"id {h['run_id']:x}, part {h['part']},")
    assert summary["particles"].startswith(f"{n} flowing,")
    assert f", {len(h['base_radii'])} base spheres" in summary["particles"]

    # Particle frames: step exactly; time, lowest and highest centre to the printed 5
    # decimals (half a unit of the last place: 5e-6). Rust's mean v_x is an f32 sum of the
    # N f32 values divided by N: N roundings, each at most 2^-24 of a partial sum, itself at
    # most Σ|v_x|, so the mean is off by at most 2^-24 Σ|v_x| (2.4e-6 here), on top of the
    # printing's 5e-6.
    rows = np.array(frames)
    assert rows.shape == (41, 5)
    assert np.array_equal(rows[:, 0], t["steps"].astype(np.float64))
    y = t["positions"][:, :, 1]
    assert np.all(np.abs(rows[:, 1] - t["times"]) <= 5e-6)
    assert np.all(np.abs(rows[:, 2] - y.min(axis=1)) <= 5e-6)
    assert np.all(np.abs(rows[:, 3] - y.max(axis=1)) <= 5e-6)
    v = t["velocities"][:, :, 0].astype(np.float64)
    mean = v.mean(axis=1)
    assert np.all(np.abs(rows[:, 4] - mean) <= 5e-6 + 2.0**-24 * (np.abs(v).sum(axis=1) + np.abs(mean)))

    # Contact frames: step and number of contacts exactly.
    c = t["contacts"]
    assert [r[0] for r in contacts] == [float(s) for s in c["steps"]]
    assert [r[2] for r in contacts] == [len(i) for i in c["i"]]
    assert [len(i) for i in c["i"]][-1] > 10, "the spheres have landed: the last frame holds contacts"
    assert all(len(c[k][f]) == len(c["i"][f]) for k in ["j", "force", "point"] for f in range(len(c["i"])))

    # Energy samples: time to 5 decimals; KE, rotational KE per particle, mean v_x and the
    # traction to the printed 7 significant digits (5e-7 relative); an exact zero prints as
    # zero.
    e = t["energy"]
    rows = np.array(energy)
    assert rows.shape == (len(e["times"]), 7) and len(rows) == 101
    assert np.max(np.abs(rows[:, 0] - e["times"])) <= 5e-6
    ours = np.column_stack([(e["translational"] + e["rotational"]) / n, e["rotational"] / n,
                            e["mean_velocity_x"], e["base_traction"]])
    assert np.all(np.abs(rows[:, 1:] - ours) <= 5e-7 * np.abs(ours))
    assert np.count_nonzero(e["base_traction"][:, 1]) > 0, "the landed spheres push on the base"

    end = t["run_end"]
    assert summary["ended"].startswith(f"{end['reason'].lower()} at step {end['step']} ")
    assert summary["regime"] == f"{end['regime'].lower()}: {end['regime_detail']}"


def test_the_header_holds_the_scene(trajectory):
    h = read(trajectory)["header"]
    assert "tiny: 96 spheres" in h["scene_text"]
    assert h["inclination_deg"] == 25.0 and h["seed"] == 1
    assert h["periodic"] == [True, False, True]
    # The scene's box is 3 x 32 x 3 particle lengths of l = 0.125.
    assert h["box_size"] == [0.375, 4.0, 0.375]
    (species,) = h["species"]
    assert species["radius"] == 0.0625 and species["core_length"] == 0.0
    assert h["contact_law"]["mu"] == 0.5 and h["contact_law"]["e_n"] == 0.88


def test_the_script_and_the_module_print_the_same_digest(trajectory):
    script = subprocess.run([sys.executable, REPOSITORY / "scripts" / "read_trajectory.py", "--json", trajectory],
                            capture_output=True, text=True, check=True).stdout
    module = subprocess.run([sys.executable, "-m", "chute_formats.trajectory", "--json", trajectory],
                            capture_output=True, text=True, check=True, cwd=PACKAGE.parent).stdout
    assert json.loads(script) == json.loads(module)
    assert json.loads(script)["frames"] == 41
    usage = subprocess.run([sys.executable, REPOSITORY / "scripts" / "read_trajectory.py"], capture_output=True,
                           text=True)
    assert usage.returncode == 2 and "--json FILE" in usage.stderr


def test_the_script_imports_the_package_of_its_checkout(tmp_path):
    # Whatever copy is installed, `from read_trajectory import read` (other scripts, the
    # viewer checks) gets the reader in the tree beside the script.
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from read_trajectory import read; "
            "import chute_formats; print(chute_formats.__file__); print(read.__module__)")
    out = subprocess.run([sys.executable, "-c", code, REPOSITORY / "scripts"], capture_output=True, text=True,
                         check=True, cwd=tmp_path).stdout.split()
    assert Path(out[0]).resolve() == PACKAGE / "__init__.py"
    assert out[1] == "chute_formats.trajectory"


def test_pip_installs_the_package(tmp_path, trajectory):
    # From a copy of the source, so that the build leaves nothing in the tree; pip builds
    # with setuptools fetched into an isolated environment, as `pip install formats/python`
    # does.
    source = tmp_path / "source"
    shutil.copytree(PACKAGE.parent, source, ignore=shutil.ignore_patterns("tests", "build", "*.egg-info",
                                                                            "__pycache__"))
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                          "--no-deps", "--target", target, source], capture_output=True, text=True)
    assert pip.returncode == 0, pip.stderr
    installed = target / "chute_formats"
    modules = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert sorted(p.name for p in installed.glob("*.py")) == modules
    _, mismatch, errors = filecmp.cmpfiles(PACKAGE, installed, modules, shallow=False)
    assert not mismatch and not errors
    version = re.search(r'^version = "(.+)"$', (PACKAGE.parent / "pyproject.toml").read_text(), re.M).group(1)
    # The installed copy alone (PYTHONPATH, from outside the tree) reads the file.
    code = ("import sys, chute_formats, chute_formats.cg; t = chute_formats.read(sys.argv[1]); "
            "print(chute_formats.__file__, chute_formats.__version__, len(t['steps']))")
    out = subprocess.run([sys.executable, "-c", code, trajectory], capture_output=True, text=True, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(target)})
    assert out.returncode == 0, out.stderr
    where, got_version, frames = out.stdout.split()
    assert Path(where) == installed / "__init__.py"
    assert (got_version, frames) == (version, "41")


def test_a_file_without_a_chute_header_is_refused(tmp_path):
    path = tmp_path / "other.mcap"
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.register_channel(topic="/other", message_encoding="json", schema_id=0)
        w.finish()
    with pytest.raises(ValueError, match=r"other\.mcap: no run header message"):
        read(path)


def string(text):
    """A bincode String: u64 byte count, then UTF-8."""
    return struct.pack("<Q", len(text)) + text.encode()


def test_run_end_records_decode_and_unknown_tags_are_named():
    # FORMAT.md, RunEnd: step, time, reason (2: BlowUp {step, particle, message}), regime
    # (2: Accelerating), detail, wall seconds, then the 1.1 statistics (tag 0: None).
    blowup = struct.pack("<QdI", 1200, 1.2, 2) + struct.pack("<QI", 1100, 7) + string("overlap")
    tail = string("detail") + struct.pack("<d", 3.5) + b"\x00"
    end = decode_run_end(blowup + struct.pack("<I", 2) + tail)
    assert end == {"step": 1200, "time": 1.2, "reason": "BlowUp",
                   "blowup": {"step": 1100, "particle": 7, "message": "overlap"}, "regime": "Accelerating",
                   "regime_detail": "detail", "wall_seconds": 3.5, "statistics": None}
    with pytest.raises(ValueError, match=r"end reason tag 3 is past the 3 known"):
        decode_run_end(struct.pack("<QdI", 1200, 1.2, 3))
    with pytest.raises(ValueError, match=r"regime tag 5 is past the 5 known \(Arrested, .*, Relaxing\)"):
        decode_run_end(blowup + struct.pack("<I", 5) + tail)
    with pytest.raises(ValueError, match=r"payload ends at byte 12, needed 16"):
        decode_run_end(struct.pack("<Qd", 1200, 1.2)[:12])


def test_a_damaged_payload_names_the_file_and_the_message(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "short.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        channel = w.register_channel(topic="/header", message_encoding="bincode2-fixint-le", schema_id=0)
        # A version (1.2) and nothing after it: the software version's length is missing.
        w.add_message(channel, log_time=0, data=struct.pack("<HH", 1, 2), publish_time=0)
        w.finish()
    with pytest.raises(ValueError, match=r"short\.mcap: /header message at log time 0 ns: payload ends at byte 4, "
                                         r"needed 12"):
        read(path)
