"""The study's scheduler lengthens replica sets judged relaxing or undetermined
(scripts/study.py): which runs it continues, to what length, when it judges again, and that
a study resumed from its work folder asks for the same. The runs and the judge are stand-ins
(rows as the sweep writes them, verdicts by length), so only the bookkeeping is tested; the
continuation itself is `chute-sim resume`'s, bit for bit (sim's resume tests)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import study  # noqa: E402


def mode(work: Path) -> study.Mode:
    # One ζ at one fixed angle (no map search), three seeds, runs of 160 lengthened up to 240.
    return study.Mode("test", [1.5], "scenes/reduced", 2.0, None, {"max_duration": 160.0}, "cpu",
                      [0.25], 4, [1, 2, 3], False, work / "report", work, angles=[30.0],
                      replica_angles=1, longest_replica=240.0)


def row(verdict: str, end: float) -> dict:
    return {"verdict": verdict, "end_time": repr(end), "wall_s": "1"}


@pytest.fixture
def judged_at(monkeypatch):
    """The judge stand-in: relaxing while the set's shortest run is below `steady_from`,
    steady from there on; records the lengths it judged."""
    calls = []
    steady_from = {"t": 240.0}

    def judge(files, cache, rows):
        shortest = min(float(r["end_time"]) for r in rows)
        calls.append(shortest)
        verdict = "steady" if shortest >= steady_from["t"] - 1e-9 else "relaxing"
        return {"row": {"verdict": verdict, "end_time": repr(shortest)}, "judge": {}, "stretch": None}

    monkeypatch.setattr(study.study_cg, "judge_replicas", judge)
    return calls, steady_from


def finish_first_runs(s: study.Study):
    """The map run (undetermined at its full length) and its two seeds (relaxing)."""
    s.rows[study.Point(1.5, 30.0)] = row("undetermined", 160.0)
    for seed in (2, 3):
        s.rows[study.Point(1.5, 30.0, f"seed-{seed}")] = row("relaxing", 160.0)
    s.judge(study.Point(1.5, 30.0))


def continue_all(s: study.Study, stop_at: dict | None = None):
    """Runs every lengthening the study asks for (a run named in `stop_at` stops by itself at
    that time, as a map run that turns steady on the way does)."""
    while items := s.lengthenings():
        for item in items:
            end = (stop_at or {}).get(item.point.name, item.duration)
            s.lengthened(item, row(s.rows[item.point]["verdict"], end))


def test_a_set_judged_relaxing_is_continued_by_half_a_run_to_the_longest_and_judged_again(tmp_path, judged_at):
    calls, _ = judged_at
    s = study.Study(mode(tmp_path), 2)
    finish_first_runs(s)
    p = study.Point(1.5, 30.0)
    assert s.judged[p]["row"]["verdict"] == "relaxing"
    # All three runs of the set, the map run among them, to 160 + 80.
    assert sorted((i.point.variant, i.duration) for i in s.lengthenings()) == [
        ("map", 240.0), ("seed-2", 240.0), ("seed-3", 240.0)]
    assert [w for w in s.wanted() if isinstance(w, study.Lengthening)] == s.lengthenings()
    # Until the last of them is continued, the judgement at 160 stands.
    first, *rest = s.lengthenings()
    s.lengthened(first, row("relaxing", 240.0))
    assert calls == [160.0] and s.row(p)["verdict"] == "relaxing"
    for item in rest:
        s.lengthened(item, row("relaxing", 240.0))
    assert calls == [160.0, 240.0] and s.row(p)["verdict"] == "steady"
    assert not s.lengthenings()


def test_a_set_still_relaxing_at_the_longest_is_reported_so_and_not_continued(tmp_path, judged_at):
    calls, steady_from = judged_at
    steady_from["t"] = 1e9
    s = study.Study(mode(tmp_path), 2)
    finish_first_runs(s)
    continue_all(s)
    assert calls == [160.0, 240.0]
    assert s.row(study.Point(1.5, 30.0))["verdict"] == "relaxing"
    assert s.set_length(study.Point(1.5, 30.0)) == 240.0


def test_the_replicas_are_chosen_by_the_map_runs_first_verdicts_whatever_a_lengthening_gives(tmp_path, judged_at):
    s = study.Study(mode(tmp_path), 2)
    finish_first_runs(s)
    p = study.Point(1.5, 30.0)
    for item in s.lengthenings():
        # The map run turns steady by itself at 200 and stops there.
        s.lengthened(item, row("steady" if item.point == p else "relaxing", 200.0 if item.point == p else 240.0))
    assert s.rows[p]["verdict"] == "steady" and s.own_verdict(p) == "undetermined"
    assert s.extended[p.name] == {"verdict": "undetermined", "duration": 240.0}
    # Continued once (it stopped early, which counts as reaching the set's length).
    assert not s.lengthenings()


def test_a_resumed_study_asks_for_the_lengthenings_it_had_not_finished(tmp_path, judged_at):
    calls, _ = judged_at
    s = study.Study(mode(tmp_path), 2)
    finish_first_runs(s)
    first = s.lengthenings()[0]
    s.lengthened(first, row("relaxing", 240.0))
    # A new process on the same work folder, with the runs' rows as the sweep folders hold them.
    again = study.Study(mode(tmp_path), 2)
    again.rows = dict(s.rows)
    again.judge(study.Point(1.5, 30.0))
    assert again.set_length(study.Point(1.5, 30.0)) == 240.0
    assert sorted(i.point.variant for i in again.lengthenings()) == sorted(
        i.point.variant for i in s.lengthenings())
    assert first not in again.lengthenings()


def test_a_zeta_with_fewer_steady_angles_than_asked_gives_seeds_to_its_next_flowing_angle(tmp_path, judged_at):
    _, steady_from = judged_at
    steady_from["t"] = 1e9
    m = mode(tmp_path)
    m.angles, m.min_steady = [30.0, 32.0], 2
    s = study.Study(m, 2)
    s.rows[study.Point(1.5, 32.0)] = row("undetermined", 160.0)
    finish_first_runs(s)
    seeds_of = lambda theta: {q for q in s.wanted() if isinstance(q, study.Point) and q.theta == theta}
    # 30° (the first in order) has its seeds; 32° waits while 30°'s set is not decided.
    assert study.replicated_points(s, 1.5) == [study.Point(1.5, 30.0)]
    assert not seeds_of(32.0)
    continue_all(s)
    assert s.decided(study.Point(1.5, 30.0)) and s.row(study.Point(1.5, 30.0))["verdict"] == "relaxing"
    assert study.replicated_points(s, 1.5) == [study.Point(1.5, 30.0), study.Point(1.5, 32.0)]
    assert seeds_of(32.0) == {study.Point(1.5, 32.0, "seed-2"), study.Point(1.5, 32.0, "seed-3")}
    # A mode that caps the sets per ζ at one gives 32° none.
    m.max_replica_sets = 1
    assert study.replicated_points(s, 1.5) == [study.Point(1.5, 30.0)]
    assert not seeds_of(32.0)
    m.max_replica_sets = None
    # Where the first set is steady, none more is asked for beyond the two.
    m.min_steady = 1
    steady = study.Study(m, 2)
    steady.rows = dict(s.rows)
    steady.judged = {p: {**j, "row": {**j["row"], "verdict": "steady"}} for p, j in s.judged.items()}
    assert study.replicated_points(steady, 1.5) == [study.Point(1.5, 30.0)]


STAND_IN_SIM = """#!/bin/sh
# chute-sim's stand-in: `resume PART` fails as the real one does for a part without a
# checkpoint when PART's name is in $NO_CHECKPOINT_PART, with another error when it is in
# $BROKEN_PART, and otherwise writes the next part; `sweep TOML -o DIR --collect` tabulates.
case "$1" in
resume)
    case "$2" in
    *"$NO_CHECKPOINT_PART") echo "error: $2: no checkpoint in the file (the run stopped before its first checkpoint); start it again" >&2; exit 1 ;;
    *"$BROKEN_PART") echo "error: $2: not an MCAP file" >&2; exit 1 ;;
    esac
    echo "resumed $2" >> "$(dirname "$2")/resumed.txt"
    touch "$(dirname "$2")/run.part$(($(ls "$(dirname "$2")" | grep -c '\\.mcap$'))).mcap" ;;
sweep)
    printf 'verdict,end_time,wall_s\\nsteady,240,1\\n' > "$4/sweep.csv" ;;
esac
"""


def run_parts(tmp_path, monkeypatch, count: int):
    """A study work folder with a run of `count` parts (run.mcap, run.part1.mcap, …) and
    chute-sim's stand-in in place."""
    sim = tmp_path / "chute-sim"
    sim.write_text(STAND_IN_SIM)
    sim.chmod(0o755)
    monkeypatch.setattr(study, "SIM", sim)
    m = mode(tmp_path)
    p = study.Point(1.5, 30.0)
    folder = tmp_path / "points" / p.name / "points"
    folder.mkdir(parents=True)
    (tmp_path / "points" / f"{p.name}.toml").write_text("")
    names = ["run.mcap"] + [f"run.part{k}.mcap" for k in range(1, count)]
    for name in names:
        (folder / name).write_text(name)
    return m, p, folder


def test_a_last_part_without_a_checkpoint_is_replaced_by_continuing_the_part_before(tmp_path, monkeypatch):
    m, p, folder = run_parts(tmp_path, monkeypatch, 3)
    monkeypatch.setenv("NO_CHECKPOINT_PART", "run.part2.mcap")
    monkeypatch.setenv("BROKEN_PART", "none")
    assert study.lengthen_run(m, p, 240.0)["verdict"] == "steady"
    # part 2 removed, then part 1 continued into part 2 again (the stand-in's new empty file).
    assert (folder / "resumed.txt").read_text().split() == ["resumed", str(folder / "run.part1.mcap")]
    assert (folder / "run.part2.mcap").read_text() == ""
    assert (folder / "run.part1.mcap").read_text() == "run.part1.mcap"


def test_any_other_failure_to_continue_leaves_every_part_in_place(tmp_path, monkeypatch):
    m, p, folder = run_parts(tmp_path, monkeypatch, 2)
    monkeypatch.setenv("NO_CHECKPOINT_PART", "none")
    monkeypatch.setenv("BROKEN_PART", "run.part1.mcap")
    with pytest.raises(SystemExit, match="lengthening .* failed"):
        study.lengthen_run(m, p, 240.0)
    assert sorted(f.name for f in folder.iterdir()) == ["run.mcap", "run.part1.mcap"]
    assert (folder / "run.part1.mcap").read_text() == "run.part1.mcap"


def test_an_angle_whose_seeds_have_started_keeps_its_place_when_the_map_grows(tmp_path):
    # 30° had its seeds when it was the middle of the flowing range; then 32° joined the map
    # and 31° became the middle: 30° stays the one angle with replicas.
    m = mode(tmp_path)
    m.angles = [30.0, 31.0, 32.0]
    s = study.Study(m, 2)
    for theta in (30.0, 31.0, 32.0):
        s.rows[study.Point(1.5, theta)] = row("undetermined", 160.0)
    assert study.replicated_points(s, 1.5) == [study.Point(1.5, 31.0)]
    (tmp_path / "points" / "zeta-1.5_theta-30.0_seed-2").mkdir(parents=True)
    assert study.replicated_points(s, 1.5) == [study.Point(1.5, 30.0)]
