#!/usr/bin/env python3
"""VTK's own Python module reads a `chute-cg export --format vtu` folder; compared with the
trajectory as scripts/read_trajectory.py reads it.

    python3 vtk_check.py EXPORT_DIR RUN.mcap

Prints one JSON object: frames and times listed by run.pvd, point counts, species counts
and the largest differences of every point array from the file; the Rust test
(cg/tests/viewing.rs) judges them.
"""

import json
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "..", "scripts"))
from read_trajectory import read  # noqa: E402

from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader  # noqa: E402


def rotate(q, v):
    """Rotates the vectors v (N,3) by the unit quaternions q (N,4) stored [x, y, z, w]."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def err(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b))) if a.size else 0.0


def main():
    export_dir, mcap_path = sys.argv[1:3]
    traj = read(mcap_path)
    h = traj["header"]
    n = len(h["particle_species"])
    collection = ET.parse(os.path.join(export_dir, "run.pvd")).getroot()
    datasets = collection.findall("./Collection/DataSet")
    times = [float(d.get("timestep")) for d in datasets]
    worst = {k: 0.0 for k in ["position", "velocity", "angular_velocity", "orientation",
                              "director", "radius", "core_length", "base_position", "field_time"]}
    points, species_counts, cell_types = [], None, set()
    for f, d in enumerate(datasets):
        reader = vtkXMLUnstructuredGridReader()
        reader.SetFileName(os.path.join(export_dir, d.get("file")))
        reader.Update()
        grid = reader.GetOutput()
        points.append(grid.GetNumberOfPoints())
        pd = grid.GetPointData()

        def get(name):
            return vtk_to_numpy(pd.GetArray(name))

        species = get("species")
        if f == 0:
            values, counts = np.unique(species, return_counts=True)
            species_counts = {str(int(v)): int(c) for v, c in zip(values, counts)}
        cell_types |= {grid.GetCellType(c) for c in range(grid.GetNumberOfCells())}
        flowing = species >= 0
        order = np.argsort(get("id")[flowing])
        pick = lambda a: a[flowing][order]  # noqa: E731
        xyz = vtk_to_numpy(grid.GetPoints().GetData())
        file_q = traj["orientations"][f]
        worst["position"] = max(worst["position"], err(pick(xyz), traj["positions"][f]))
        worst["velocity"] = max(worst["velocity"], err(pick(get("velocity")), traj["velocities"][f]))
        worst["angular_velocity"] = max(worst["angular_velocity"],
                                        err(pick(get("angular_velocity")), traj["angular_velocities"][f]))
        worst["orientation"] = max(worst["orientation"], err(pick(get("orientation")), file_q))
        axis = rotate(file_q.astype(np.float64), np.tile([1.0, 0.0, 0.0], (n, 1)))
        worst["director"] = max(worst["director"], err(pick(get("director")), axis))
        sp = [h["species"][s] for s in h["particle_species"]]
        worst["radius"] = max(worst["radius"], err(pick(get("radius")), [s["radius"] for s in sp]))
        worst["core_length"] = max(worst["core_length"],
                                   err(pick(get("core_length")), [s["core_length"] for s in sp]))
        worst["base_position"] = max(worst["base_position"], err(xyz[~flowing], h["base_centres"]))
        field_time = vtk_to_numpy(grid.GetFieldData().GetArray("TimeValue"))[0]
        worst["field_time"] = max(worst["field_time"], abs(field_time - times[f]))
    print(json.dumps({
        "pvd_times": times,
        "file_times": [float(t) for t in traj["times"]],
        "points": points,
        "particles": n,
        "base_spheres": len(h["base_radii"]),
        "species_counts": species_counts,
        "cell_types": sorted(cell_types),
        "worst": worst,
    }))


if __name__ == "__main__":
    main()
