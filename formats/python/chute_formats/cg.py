"""chute-cg's output folders as pandas DataFrames with units.

    import chute_formats.cg as cg
    df = cg.load_profiles("out/")              # profiles.csv: one row per (w, y)
    df.attrs["units"]["sigma_k_xx"]            # 'M L^-1 T^-2'
    bulk = df[df.w == 0.01]                    # the profile of one kernel width

The CSV files of chute-cg (docs/cg.md, docs/viewing.md) head each column `name [unit]`, the
units written in the trajectory's mass M, length L and time T (what those are is named in
metadata.json, `units`). A loaded table has the columns named without the unit, in the
file's order, and `df.attrs["units"]`: a dict column -> unit string as written ("1" for a
dimensionless quantity; None for a column whose header has no unit, such as history.csv's
`step`). pandas keeps `attrs` through copies, selections and most per-table operations, not
through every one (concat and merge may drop them): take the units from the loaded table.

Numbers are parsed to the nearest float64, so a value is exactly the one chute-cg wrote (in
shortest round-trip notation); an empty cell (a missing value, docs/cg.md) is NaN.

Each loader takes the output folder (what `-o` named) and raises FileNotFoundError naming
the folder and the missing file when the folder is not such an output, and ValueError
naming the file, line and column when a header or cell is not chute-cg's.
"""

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

# A header cell: the name, then optionally one space and the unit in square brackets.
HEADER_CELL = re.compile(r"^(?P<name>[^\s\[\]]+)(?: \[(?P<unit>[^\[\]]+)\])?$")


def split_header(cell):
    """(name, unit) of one CSV header cell `name [unit]`; unit None for a bare `name`.
    Raises ValueError for anything else (an unclosed bracket, a space in the name)."""
    m = HEADER_CELL.match(cell)
    if m is None:
        raise ValueError(f"header cell {cell!r} is not `name [unit]` nor a bare name")
    return m.group("name"), m.group("unit")


def output_file(folder, name, command):
    """The path of the output `name` in `folder`; FileNotFoundError naming both, and the
    chute-cg command that writes it, when it is not there."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder (expected the output folder of `chute-cg {command}`)")
    path = folder / name
    if not path.is_file():
        raise FileNotFoundError(f"{folder} is not a `chute-cg {command}` output folder: it has no {name}")
    return path


def parse_cell(text, kind):
    """One CSV cell as a number of `kind` ("float": empty is NaN; "int"; "bool": 0 or 1).
    ValueError for anything else (the caller adds the file, line and column)."""
    if kind == "float":
        # float() rounds correctly, so the value is the float64 that chute-cg wrote as the
        # shortest round-trip text; pandas' own CSV parser does not promise the last bit
        # (and pandas 3 deprecates its float_precision option).
        return float(text) if text else math.nan
    if kind == "int":
        return int(text)
    if text not in ("0", "1"):
        raise ValueError(f"{text!r} is not 0 or 1")
    return text == "1"


def load_table(path, kinds=None):
    """A chute-cg CSV as a DataFrame: columns named without units, the units in
    `df.attrs["units"]` (module docstring). Every column is float64 unless `kinds` (dict
    name -> "int" or "bool") says otherwise. ValueError naming the file, line and column
    for a header that is not chute-cg's (a malformed cell, a repeated name), a row of the
    wrong length or a cell that is not a number."""
    kinds = kinds or {}
    with open(path, newline="", encoding="utf-8") as f:
        rows = csv.reader(f)
        header = next(rows, None)
        if not header:
            raise ValueError(f"{path}: empty file, no header line")
        names, units = [], {}
        for k, cell in enumerate(header):
            try:
                name, unit = split_header(cell)
            except ValueError as e:
                raise ValueError(f"{path}: line 1, column {k + 1}: {e}") from None
            if name in units:
                raise ValueError(f"{path}: line 1, column {k + 1}: the name {name!r} appears twice")
            names.append(name)
            units[name] = unit
        columns = [[] for _ in names]
        for row in rows:
            if len(row) != len(names):
                raise ValueError(f"{path}: line {rows.line_num}: {len(row)} cells, the header has {len(names)}")
            for k, (name, text) in enumerate(zip(names, row)):
                try:
                    columns[k].append(parse_cell(text, kinds.get(name, "float")))
                except ValueError as e:
                    raise ValueError(f"{path}: line {rows.line_num}, column {k + 1} ({name}): {e}") from None
    dtypes = {"float": np.float64, "int": np.int64, "bool": np.bool_}
    df = pd.DataFrame({name: np.array(values, dtype=dtypes[kinds.get(name, "float")])
                       for name, values in zip(names, columns)})
    df.attrs["units"] = units
    return df


def load_profiles(folder):
    """profiles.csv of `chute-cg profile -o FOLDER`: one row per (w, y), grouped by width in
    the order of `--w`, every value a float64 (counts such as `frames` included), NaN where
    the cell is empty (velocity-like fields where no mass is, σ^c without contacts).
    Units in `df.attrs["units"]` (module docstring); the columns are those of `chute-cg
    columns` (docs/cg.md)."""
    return load_table(output_file(folder, "profiles.csv", "profile"))


def load_orientation(folder):
    """orientation.csv of `chute-cg profile`: the histogram of the angle of each rod's x-y
    projection to the flow direction, folded into [-90, 90) degrees, one row per bin:
    angle_low, angle_high (deg) and probability_density (per degree). Units in
    `df.attrs["units"]`."""
    return load_table(output_file(folder, "orientation.csv", "profile"))


def load_history(folder):
    """history.csv of `chute-cg history -o FOLDER`: one row per energy sample of the run
    (docs/viewing.md): t, step (int64), the kinetic energies per flowing particle, mean_v_x,
    base_traction_x/y/z (NaN in files of format 1.0) and in_steady_window as a bool (inside
    the steady window the run recorded). Units in `df.attrs["units"]`."""
    path = output_file(folder, "history.csv", "history")
    return load_table(path, kinds={"step": "int", "in_steady_window": "bool"})


def load_json(path):
    """A JSON object from `path`; ValueError naming the file, line and column when it is not
    JSON, or not an object."""
    try:
        with open(path, encoding="utf-8") as f:
            value = json.load(f)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a JSON object, found {type(value).__name__}")
    return value


def load_metadata(folder):
    """metadata.json of `chute-cg profile` as a dict (docs/cg.md): software, command line,
    inputs, params, grids (per width: y_min, spacing, count), units (what M, L and T are),
    frames used, notes and warnings, and the column table (name, unit, description)."""
    return load_json(output_file(folder, "metadata.json", "profile"))


def load_regime(folder):
    """regime.json of `chute-cg history` as a dict (docs/viewing.md): the verdict, the
    steady window and the run's end record with its regime statistics."""
    return load_json(output_file(folder, "regime.json", "history"))
