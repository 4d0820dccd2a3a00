"""Shared fixtures: one short chute-sim run and chute-cg's outputs of it, made once per test
session in a temporary folder.

The programs are $CHUTE_SIM and $CHUTE_CG (the Rust test tests/python_package.rs passes the
release binaries it was built with), else this checkout's target/release ones.
"""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parents[3]

# scenes/tiny-spheres.toml: 96 spheres falling onto the base of a 3l x 3l cell. Two time
# units give 41 particle frames and 4 contact frames, the last ones with tens of contacts
# (the spheres land about t = 1), in a second or two of one core.
SCENE = REPOSITORY / "scenes" / "tiny-spheres.toml"
DURATION = "2"
WIDTHS = [0.01, 0.02]


def program(variable, name):
    """The program named by the environment variable, or target/release/NAME; fails the
    test session with what to do when neither is there."""
    path = Path(os.environ.get(variable, REPOSITORY / "target" / "release" / name))
    if not path.is_file():
        pytest.fail(f"{name} not found at {path}: `cargo build --release`, or set {variable}", pytrace=False)
    return path


def run(*args, cwd):
    """Runs a command; a failure shows its stderr."""
    out = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.fail(f"{' '.join(map(str, args))} exited {out.returncode}:\n{out.stderr}", pytrace=False)
    return out.stdout


@pytest.fixture(scope="session")
def sim():
    """Path of chute-sim."""
    return program("CHUTE_SIM", "chute-sim")


@pytest.fixture(scope="session")
def cg_program():
    """Path of chute-cg."""
    return program("CHUTE_CG", "chute-cg")


@pytest.fixture(scope="session")
def work(tmp_path_factory):
    """The session's scratch folder."""
    return tmp_path_factory.mktemp("chute")


@pytest.fixture(scope="session")
def simulated(sim, work):
    """(path of the trajectory file, chute-sim's `run --json` summary of it)."""
    path = work / "run.mcap"
    summary = run(sim, "run", SCENE, "-o", path, "--duration", DURATION, "--quiet", "--json",
                  "--cache-dir", work / "cache", cwd=work)
    return path, json.loads(summary)


@pytest.fixture(scope="session")
def trajectory(simulated):
    """Path of the trajectory file."""
    return simulated[0]


@pytest.fixture(scope="session")
def widths():
    """The kernel widths given to `chute-cg profile`, in order."""
    return WIDTHS


@pytest.fixture(scope="session")
def profile_folder(cg_program, trajectory, work):
    """Output folder of `chute-cg profile` over the whole run, two widths."""
    folder = work / "profile"
    run(cg_program, "profile", trajectory, "-o", folder, "--w", ",".join(map(str, WIDTHS)), "--all-frames",
        cwd=work)
    return folder


@pytest.fixture(scope="session")
def merged_profile_folder(cg_program, trajectory, work):
    """Output folder of `chute-cg profile` as `profile_folder`, made in two commands: the
    first width, then the others added to the folder (docs/cg.md, adding widths)."""
    folder = work / "merged-profile"
    for widths in (WIDTHS[:1], WIDTHS):
        run(cg_program, "profile", trajectory, "-o", folder, "--w", ",".join(map(str, widths)),
            "--all-frames", cwd=work)
    return folder


@pytest.fixture(scope="session")
def history_folder(cg_program, trajectory, work):
    """Output folder of `chute-cg history`."""
    folder = work / "history"
    run(cg_program, "history", trajectory, "-o", folder, cwd=work)
    return folder
