"""The loaders of chute-cg's outputs against the files (values, units, rows per grid point
and width), against metadata.json and the trajectory, and their errors."""

import csv
import json
import math
import re

import numpy as np
import pytest

from chute_formats import cg, read


def csv_file(path):
    """(names, units, rows of cells as text) of a CSV, with the header split here on its own."""
    with open(path, newline="") as f:
        header, *rows = list(csv.reader(f))
    cells = [re.fullmatch(r"(\w+)(?: \[(.+)\])?", h) for h in header]
    assert all(cells), header
    return [c.group(1) for c in cells], [c.group(2) for c in cells], rows


def assert_frame_is_the_csv(df, path):
    """Columns in order, units, and every cell: an empty cell is NaN, any other the float64
    of its text exactly (the loader promises exact values, so no tolerance)."""
    names, units, rows = csv_file(path)
    assert list(df.columns) == names
    assert df.attrs["units"] == dict(zip(names, units))
    assert len(df) == len(rows)
    for k, name in enumerate(names):
        text = [row[k] for row in rows]
        values = df[name].to_numpy(dtype=np.float64)
        expected = np.array([float(x) if x else math.nan for x in text])
        assert np.array_equal(values, expected, equal_nan=True), name


def test_profiles_are_the_csv_with_units(profile_folder):
    df = cg.load_profiles(profile_folder)
    assert_frame_is_the_csv(df, profile_folder / "profiles.csv")
    assert all(dtype == np.float64 for dtype in df.dtypes)
    units = df.attrs["units"]
    assert (units["w"], units["rho"], units["V_x"], units["sigma_k_xx"], units["S"]) == \
        ("L", "M L^-3", "L T^-1", "M L^-1 T^-2", "1")
    # The column table of metadata.json names the same columns with the same units.
    meta = cg.load_metadata(profile_folder)
    assert [(c["name"], c["unit"]) for c in meta["columns"]] == list(units.items())


def test_profiles_have_one_row_per_grid_point_per_width(profile_folder, widths):
    df = cg.load_profiles(profile_folder)
    meta = cg.load_metadata(profile_folder)
    assert meta["params"]["widths"] == widths
    grids = {w: grid for w, grid in meta["grids"]}
    assert list(df["w"].unique()) == widths, "grouped by width in the order of --w"
    assert len(df) == sum(grids[w]["count"] for w in widths)
    for w in widths:
        rows = df[df["w"] == w]
        grid = grids[w]
        # By default each width has its own grid of spacing w/2 (docs/cg.md, Grid).
        assert grid["spacing"] == w / 2 and len(rows) == grid["count"]
        expected = grid["y_min"] + grid["spacing"] * np.arange(grid["count"])
        # y_min + k dy, however chute-cg rounds it: to a few ulps (8.9e-16) of the box
        # height 4.
        assert np.max(np.abs(rows["y"].to_numpy() - expected)) <= 4e-15


def test_profiles_are_the_density_and_momentum_of_the_trajectory(profile_folder, trajectory):
    # Across the two readers: the rows of each width, at their y, hold ρ and ρV_x = ⟨P_x⟩
    # recomputed here from the frames that chute_formats reads, with the kernel of
    # docs/cg.md: ρ(y) = ⟨Σ_p m φ(y − y_p)⟩ over the frames, φ(u) = exp(−u²/2w²) /
    # (A √(2π) w erf(c/√2)) for |u| < c·w. Both sides sum the same float64 terms in other
    # orders, and chute-cg advances the exponential by a recurrence reseeded every 64 grid
    # points: they agree to ~1e-14 of the peak (3e-15 seen), so 1e-12 catches any row
    # out of place or any width's grid mislabelled while leaving room for rounding.
    t = read(trajectory)
    df = cg.load_profiles(profile_folder)
    meta = cg.load_metadata(profile_folder)
    n, mass = len(t["header"]["particle_species"]), t["header"]["species"][0]["mass"]
    assert meta["frames"] == len(t["steps"]) and meta["particles"] == n
    assert (df["frames"] == len(t["steps"])).all() and (df["particles"] == n).all()
    c, area = meta["params"]["cutoff_factor"], meta["area"]
    y_p = t["positions"][:, :, 1].astype(np.float64).ravel()
    v_p = t["velocities"][:, :, 0].astype(np.float64).ravel()
    for w in meta["params"]["widths"]:
        rows = df[df["w"] == w]
        u = rows["y"].to_numpy()[:, None] - y_p[None, :]
        phi = np.where(np.abs(u) < c * w, np.exp(-u * u / (2 * w * w)), 0.0) / (
            area * math.sqrt(2 * math.pi) * w * math.erf(c / math.sqrt(2)))
        rho = mass * phi.sum(axis=1) / len(t["steps"])
        momentum = mass * (phi * v_p).sum(axis=1) / len(t["steps"])
        assert np.max(np.abs(rows["rho"].to_numpy() - rho)) <= 1e-12 * rho.max(), w
        inside = rows["rho"].to_numpy() > 0
        got = (rows["rho"] * rows["V_x"]).to_numpy()[inside]
        assert np.max(np.abs(got - momentum[inside])) <= 1e-12 * np.abs(momentum).max(), w


def test_a_folder_with_widths_added_loads_as_the_one_made_at_once(profile_folder, merged_profile_folder,
                                                                 widths):
    merged, at_once = cg.load_profiles(merged_profile_folder), cg.load_profiles(profile_folder)
    # Every value exactly, NaN where the other has NaN; the same units.
    assert merged.equals(at_once)
    assert merged.attrs == at_once.attrs
    assert cg.load_orientation(merged_profile_folder).equals(cg.load_orientation(profile_folder))
    meta = cg.load_metadata(merged_profile_folder)
    assert meta["params"]["widths"] == widths
    # The first command's widths, kept by the second.
    assert [c["widths"] for c in meta["earlier_commands"]] == [widths[:1]]


def test_velocities_are_missing_where_there_is_no_mass(profile_folder):
    df = cg.load_profiles(profile_folder)
    empty = df["rho"] == 0
    assert empty.any() and (~empty).any()
    assert df.loc[empty, "V_x"].isna().all() and df.loc[~empty, "V_x"].notna().all()
    assert (df.loc[empty, "sigma_k_xx"] == 0).all()


def test_orientation_is_the_csv_and_a_density(profile_folder):
    df = cg.load_orientation(profile_folder)
    assert_frame_is_the_csv(df, profile_folder / "orientation.csv")
    assert df.attrs["units"] == {"angle_low": "deg", "angle_high": "deg", "probability_density": "deg^-1"}
    bins = cg.load_metadata(profile_folder)["params"]["orientation_bins"]
    assert len(df) == bins
    assert df["angle_low"].iloc[0] == -90 and df["angle_high"].iloc[-1] == 90
    assert (df["angle_low"].iloc[1:].to_numpy() == df["angle_high"].iloc[:-1].to_numpy()).all()
    # A probability density per degree: it sums to 1 over the bins, to rounding.
    assert abs((df["probability_density"] * (df["angle_high"] - df["angle_low"])).sum() - 1) <= 1e-12


def test_metadata_is_the_json(profile_folder):
    with open(profile_folder / "metadata.json") as f:
        assert cg.load_metadata(profile_folder) == json.load(f)


def test_history_is_the_energy_channel(history_folder, trajectory):
    df = cg.load_history(history_folder)
    assert_frame_is_the_csv(df, history_folder / "history.csv")
    assert df["step"].dtype == np.int64 and df["in_steady_window"].dtype == bool
    assert df.attrs["units"]["t"] == "T" and df.attrs["units"]["step"] is None
    t = read(trajectory)
    e, n = t["energy"], len(t["header"]["particle_species"])
    # docs/viewing.md: the file's values exactly, the energies the file's divided by N_p.
    assert np.array_equal(df["step"].to_numpy(), e["steps"].astype(np.int64))
    assert np.array_equal(df["t"].to_numpy(), e["times"])
    assert np.array_equal(df["ke_translational_per_particle"].to_numpy(), e["translational"] / n)
    assert np.array_equal(df["mean_v_x"].to_numpy(), e["mean_velocity_x"])
    assert np.array_equal(df[["base_traction_x", "base_traction_y", "base_traction_z"]].to_numpy(),
                          e["base_traction"])
    # The run recorded no steady window (verdict undetermined).
    assert not df["in_steady_window"].any()
    regime = cg.load_regime(history_folder)
    end = t["run_end"]
    assert regime["steady_window"] is None
    assert {k: regime["end"][k] for k in ["step", "time", "reason", "regime"]} == \
        {k: end[k] for k in ["step", "time", "reason", "regime"]}


@pytest.mark.parametrize("load, missing", [(cg.load_profiles, "profiles.csv"), (cg.load_orientation, "orientation.csv"),
                                           (cg.load_metadata, "metadata.json"), (cg.load_history, "history.csv"),
                                           (cg.load_regime, "regime.json")])
def test_a_folder_that_is_not_an_output_names_the_missing_file(tmp_path, load, missing):
    with pytest.raises(FileNotFoundError, match=rf"{re.escape(str(tmp_path))} is not a `chute-cg \w+` output folder: "
                                                rf"it has no {re.escape(missing)}"):
        load(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"nowhere: no such folder"):
        load(tmp_path / "nowhere")


@pytest.mark.parametrize("text, error", [
    ("w [L],rho [M L^-3\n", r"line 1, column 2: header cell 'rho \[M L\^-3' is not `name \[unit\]`"),
    ("w [L],w [L]\n", r"line 1, column 2: the name 'w' appears twice"),
    ("w [L],rho [M L^-3]\n1e-2\n", r"line 2: 1 cells, the header has 2"),
    ("w [L],rho [M L^-3]\n1e-2,0e0\n1e-2,heavy\n", r"line 3, column 2 \(rho\): could not convert string"),
    ("", r"empty file, no header line"),
])
def test_a_malformed_table_names_the_file_line_and_column(tmp_path, text, error):
    (tmp_path / "profiles.csv").write_text(text)
    with pytest.raises(ValueError, match=re.escape(str(tmp_path / "profiles.csv")) + ": " + error):
        cg.load_profiles(tmp_path)


def test_a_history_flag_other_than_0_or_1_is_refused(tmp_path):
    (tmp_path / "history.csv").write_text("t [T],step,in_steady_window\n0e0,0,1\n1e0,10,2\n")
    with pytest.raises(ValueError, match=r"history\.csv: line 3, column 3 \(in_steady_window\): '2' is not 0 or 1"):
        cg.load_history(tmp_path)


def test_metadata_that_is_not_json_names_the_line(tmp_path):
    (tmp_path / "metadata.json").write_text('{\n  "software": "chute-cg",\n  oops\n}\n')
    with pytest.raises(ValueError, match=r"metadata\.json: not JSON: .* at line 3, column 3"):
        cg.load_metadata(tmp_path)
