"""The study's reading of chute-cg's profiles (scripts/study_cg.py): the spread that the
kernel's averaging of a curved profile makes by itself, against its closed form."""

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import study_cg  # noqa: E402


def write_profiles(folder: Path, widths, ys, column, values_of):
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"w [L],y [L],rho [M L^-3],{column} [M L^-1 T^-2]"]
    for w in widths:
        lines += [f"{w},{y},1.0,{values_of(w, y)}" for y in ys]
    (folder / "profiles.csv").write_text("\n".join(lines) + "\n")


def analysis(folder: Path, widths, moments, bulk):
    return study_cg.KineticAnalysis(widths, bulk, (0.0, 1.0), 1, {}, [], moments, folder)


def test_a_parabola_smoothed_to_each_width_rises_by_its_curvature_times_the_added_variance(tmp_path):
    # f(y) = 1 + y²: a Gaussian of variance s² adds s² everywhere (away from the ends of the
    # profile), so the bulk means over widths of second moments m_k are 1 + ⟨y²⟩ + m_k − m_0.
    ys = [-5.0 + 0.01 * k for k in range(1001)]
    widths, moments = [0.05, 0.2, 0.4], [0.0025, 0.04, 0.16]
    write_profiles(tmp_path, widths, ys, "sigma_k_zz", lambda w, y: 1.0 + y * y)
    an = analysis(tmp_path, widths, moments, (-1.0, 1.0))
    inside = [1.0 + y * y for y in ys if -1.0 <= y <= 1.0]
    base = sum(inside) / len(inside)
    means = [base + m - moments[0] for m in moments]
    expected = (max(means) - min(means)) / (sum(means) / len(means))
    assert math.isclose(an.smoothed_spread("sigma_k_zz", 2), expected, rel_tol=1e-4)
    # Up to the first width alone nothing is smoothed.
    assert an.smoothed_spread("sigma_k_zz", 0) == 0.0


def test_a_straight_profile_keeps_its_bulk_mean_at_every_width(tmp_path):
    # A line is unchanged by a symmetric kernel (away from the ends): no spread, whatever w.
    ys = [-5.0 + 0.01 * k for k in range(1001)]
    widths, moments = [0.05, 0.4], [0.0025, 0.16]
    write_profiles(tmp_path, widths, ys, "sigma_k_yy", lambda w, y: 2.0 + 0.3 * y)
    an = analysis(tmp_path, widths, moments, (-1.0, 1.0))
    assert an.smoothed_spread("sigma_k_yy", 1) < 1e-9


def judged_relaxing(members: int) -> dict:
    """chute-sim judge's answer for seeds whose mean is still decelerating at the common end."""
    return {"regime": "Relaxing", "detail": "Relaxing the replicas' mean", "statistics": None,
            "stretch": None, "members": [{"seed": k + 1} for k in range(members)]}


def test_a_replica_set_whose_every_seed_came_to_rest_is_arrested():
    # ζ = 3 at 30° (25 December): the seeds stopped at rest at 198, 233 and 233; their
    # common stretch ends at 198, where the mean still decelerates.
    rows = [{"verdict": "arrested", "end_time": t, "wall_s": "1"} for t in ("198.0", "233.4", "233.4")]
    row = study_cg.replica_result(judged_relaxing(3), rows)["row"]
    assert row["verdict"] == "arrested" and row["arrested_seeds"] == "3"
    assert "233.4" in row["detail"]


def test_a_replica_set_with_one_seed_at_rest_keeps_the_judges_verdict_and_counts_it():
    rows = [{"verdict": v, "end_time": "240.0", "wall_s": "1"} for v in ("arrested", "undetermined", "relaxing")]
    row = study_cg.replica_result(judged_relaxing(3), rows)["row"]
    assert row["verdict"] == "relaxing" and row["arrested_seeds"] == "1"
