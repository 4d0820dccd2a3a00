#!/usr/bin/env python3
"""OVITO's own Python module reads a `chute-cg export --format xyz` folder; compared with the
trajectory as scripts/read_trajectory.py reads it, and one frame rendered headless.

    python3 ovito_check.py EXPORT_DIR RUN.mcap RENDER.png

Prints one JSON object: what OVITO read (frames, counts, types, cell, times) and the largest
differences from the trajectory file; the Rust test (cg/tests/viewing.rs) judges them.
The render (the last frame) uses OVITO's Tachyon software ray tracer (no OpenGL, no display),
particles drawn as spherocylinders, and reports how much of the picture is not background.
"""

import glob
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "..", "scripts"))
from read_trajectory import read  # noqa: E402

from ovito.io import import_file  # noqa: E402
from ovito.vis import ParticlesVis, TachyonRenderer, Viewport  # noqa: E402


def rotate(q, v):
    """Rotates the vectors v (N,3) by the unit quaternions q (N,4) stored [x, y, z, w]."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quarter_turn_z_to_x(q):
    """q ⊗ r with r the +90° turn about y, in float64: what the export should write."""
    s = np.sqrt(0.5)
    x, y, z, w = (q[:, k].astype(np.float64) for k in range(4))
    # Hamilton product (x, y, z, w) · (0, s, 0, s).
    return np.stack([s * (x - z), s * (w + y), s * (z + x), s * (w - y)], axis=1)


def main():
    export_dir, mcap_path, render_path = sys.argv[1:4]
    traj = read(mcap_path)
    h = traj["header"]
    n, nb = len(h["particle_species"]), len(h["base_radii"])
    pipeline = import_file(sorted(glob.glob(os.path.join(export_dir, "frame_*.xyz"))))
    frames = pipeline.source.num_frames
    worst = {"position": 0.0, "velocity": 0.0, "angular_velocity": 0.0, "orientation": 0.0,
             "axis": 0.0, "base_position": 0.0, "time": 0.0, "radius": 0.0, "core_length": 0.0}
    type_counts = None
    for f in range(frames):
        data = pipeline.compute(f)
        p = data.particles
        types = {t.id: t.name for t in p.particle_types.types}
        names = np.array([types[i] for i in p.particle_types[...]])
        if f == 0:
            type_counts = {str(k): int(v) for k, v in zip(*np.unique(names, return_counts=True))}
            cell = data.cell[...].tolist()
            pbc = list(data.cell.pbc)
        flowing = names != "base"
        ident = p["Particle Identifier"][...]
        order = np.argsort(ident[flowing])
        pos = np.asarray(p.positions[...])[flowing][order]
        vel = np.asarray(p["Velocity"][...])[flowing][order]
        omega = np.asarray(p["Angular Velocity"][...])[flowing][order]
        q = np.asarray(p["Orientation"][...])[flowing][order]
        shape = np.asarray(p["Aspherical Shape"][...])[flowing][order]
        radius = np.asarray(p["Radius"][...])[flowing][order]
        species = [h["species"][s] for s in h["particle_species"]]
        file_q = traj["orientations"][f]

        def err(a, b):
            return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)))) if len(a) else 0.0

        worst["position"] = max(worst["position"], err(pos.astype(np.float32), traj["positions"][f]))
        worst["velocity"] = max(worst["velocity"], err(vel.astype(np.float32), traj["velocities"][f]))
        worst["angular_velocity"] = max(worst["angular_velocity"],
                                        err(omega.astype(np.float32), traj["angular_velocities"][f]))
        worst["orientation"] = max(worst["orientation"], err(q, quarter_turn_z_to_x(file_q)))
        # What OVITO draws: its local z axis, turned by the quaternion it read, is the rod axis.
        drawn_axis = rotate(q, np.tile([0.0, 0.0, 1.0], (len(q), 1)))
        rod_axis = rotate(file_q.astype(np.float64), np.tile([1.0, 0.0, 0.0], (len(q), 1)))
        worst["axis"] = max(worst["axis"], err(drawn_axis, rod_axis))
        worst["radius"] = max(worst["radius"], err(radius, [s["radius"] for s in species]),
                              err(shape[:, 0], [s["radius"] for s in species]))
        worst["core_length"] = max(worst["core_length"], err(shape[:, 2], [s["core_length"] for s in species]))
        base = np.asarray(p.positions[...])[~flowing]
        worst["base_position"] = max(worst["base_position"], err(base.astype(np.float32), h["base_centres"]))
        worst["time"] = max(worst["time"], abs(data.attributes["Time"] - float(traj["times"][f])))

    # The last frame, y up (chute's normal to the base), seen from the front and above.
    pipeline.add_to_scene()
    last = pipeline.compute(frames - 1)
    last.particles.vis.shape = ParticlesVis.Shape.Spherocylinder
    last.cell.vis.enabled = False
    vp = Viewport(type=Viewport.Type.Perspective, camera_dir=(-0.5, -0.45, -1.0),
                  camera_up=(0.0, 1.0, 0.0))
    vp.zoom_all()
    vp.render_image(filename=render_path, size=(480, 360), background=(1.0, 1.0, 1.0),
                    frame=frames - 1, renderer=TachyonRenderer(ambient_occlusion=False))
    from PIL import Image
    pixels = np.asarray(Image.open(render_path).convert("RGB")).reshape(-1, 3)
    background = np.all(pixels >= 250, axis=1)
    print(json.dumps({
        "frames": frames,
        "file_frames": int(len(traj["times"])),
        "particles": n,
        "base_spheres": nb,
        "type_counts": type_counts,
        "cell": cell,
        "pbc": pbc,
        "worst": worst,
        "render": {"covered_fraction": float(1.0 - background.mean()),
                   "colours": int(len(np.unique(pixels, axis=0)))},
    }))


if __name__ == "__main__":
    main()
