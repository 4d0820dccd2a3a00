"""Read a chute trajectory file (MCAP) with numpy and the official `mcap` package only.

    python3 -m chute_formats.trajectory FILE          # header and a summary of the frames
    python3 -m chute_formats.trajectory --json FILE   # a JSON digest (used by the Rust tests)

(`python3 scripts/read_trajectory.py` in the repository is the same command.)

From Python: `read(path)` returns a dict of numpy arrays (see its docstring). The byte layout
of every message is in formats/FORMAT.md; this module is a second, independent reader of it
(the Rust crate chute-formats is the first).
"""

import json
import math
import struct
import sys

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

FORMAT_MAJOR = 1
ENCODING = "bincode2-fixint-le"
MAGIC = b"\x89MCAP0\r\n"


def messages(f):
    """(channel, message) pairs in file order. A finished file ends with the MCAP magic and
    is read through its summary; a killed run's file has none and is read linearly."""
    size = f.seek(0, 2)
    finished = False
    if size >= len(MAGIC):
        f.seek(size - len(MAGIC))
        finished = f.read() == MAGIC
    f.seek(0)
    reader = make_reader(f) if finished else NonSeekingReader(f, validate_crcs=True)
    for _schema, channel, message in reader.iter_messages(log_time_order=False):
        yield channel, message


class Payload:
    """Little-endian cursor over one bincode2-fixint-le message payload. Each method reads
    one value of the named type at the cursor and moves past it; reading past the end is a
    ValueError giving the payload's length."""

    def __init__(self, data):
        self.data = memoryview(data)
        self.pos = 0

    def take(self, n):
        """The next `n` bytes, as a memoryview."""
        if self.pos + n > len(self.data):
            raise ValueError(f"payload ends at byte {len(self.data)}, needed {self.pos + n}")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def scalar(self, fmt):
        """One struct-module scalar of format `fmt` (little-endian)."""
        size = struct.calcsize("<" + fmt)
        return struct.unpack("<" + fmt, self.take(size))[0]

    def u8(self):
        """An unsigned 8-bit integer."""
        return self.scalar("B")

    def u16(self):
        """An unsigned 16-bit integer."""
        return self.scalar("H")

    def u32(self):
        """An unsigned 32-bit integer."""
        return self.scalar("I")

    def u64(self):
        """An unsigned 64-bit integer."""
        return self.scalar("Q")

    def f64(self):
        """An IEEE 754 double."""
        return self.scalar("d")

    def boolean(self):
        """A bool: one byte, non-zero is true."""
        return self.u8() != 0

    def string(self):
        """A String: u64 byte count, then UTF-8."""
        n = self.u64()
        return bytes(self.take(n)).decode("utf-8")

    def fixed(self, fmt, count):
        """A fixed-size array [T; count] of scalars of format `fmt`, as a list."""
        return [self.scalar(fmt) for _ in range(count)]

    def array(self, dtype, width):
        """A Vec of `width`-component tuples: u64 count, then the flat components."""
        n = self.u64()
        dtype = np.dtype(dtype).newbyteorder("<")
        flat = np.frombuffer(self.take(n * width * dtype.itemsize), dtype=dtype)
        return flat.reshape((n, width)) if width > 1 else flat

    def option(self, read_value):
        """An Option: tag byte 0 (None) or 1, then the value read by `read_value`."""
        return read_value() if self.u8() == 1 else None


def decode_header(data):
    """RunHeader as a dict; refuses a newer major version before decoding the rest."""
    p = Payload(data)
    major, minor = p.u16(), p.u16()
    if major > FORMAT_MAJOR:
        raise ValueError(f"format version {major}.{minor} is newer than supported major {FORMAT_MAJOR}")
    h = {"format_major": major, "format_minor": minor}
    h["software_version"] = p.string()
    h["run_id"] = p.u64()
    h["part"] = p.u32()
    h["scene_text"] = p.string()
    h["units"] = {"length": p.string(), "time": p.string(), "mass": p.string()}
    h["box_size"] = p.fixed("d", 3)
    h["periodic"] = [p.boolean() for _ in range(3)]
    h["gravity"] = p.fixed("d", 3)
    h["inclination_deg"] = p.f64()
    h["dt"] = p.f64()
    h["seed"] = p.u64()
    names = ["k_n", "k_t", "gamma_n", "gamma_t", "mu", "e_n"]
    h["contact_law"] = {name: p.f64() for name in names}
    h["contact_time"] = p.f64()
    species = []
    for _ in range(p.u64()):
        names = ["radius", "core_length", "density", "mass", "inertia_parallel", "inertia_perpendicular"]
        species.append({name: p.f64() for name in names})
    h["species"] = species
    h["particle_species"] = p.array("u2", 1)
    h["base_centres"] = p.array("f4", 3)
    h["base_radii"] = p.array("f4", 1)
    h["wall_y"] = p.option(p.f64)
    h["particle_interval"] = p.u64()
    h["contact_interval"] = p.u64()
    return h


def decode_particles(data):
    """ParticleFrame as (step, time, positions (N,3), orientations (N,4) [x, y, z, w],
    velocities (N,3), angular_velocities (N,3)), the arrays float32."""
    p = Payload(data)
    step, time = p.u64(), p.f64()
    return step, time, p.array("f4", 3), p.array("f4", 4), p.array("f4", 3), p.array("f4", 3)


def decode_contacts(data):
    """ContactFrame as (step, time, i (M,), j (M,) partner codes, force (M,3), point (M,3))."""
    p = Payload(data)
    step, time = p.u64(), p.f64()
    return step, time, p.array("u4", 1), p.array("u4", 1), p.array("f4", 3), p.array("f4", 3)


# Payload length of a format 1.0 EnergySample (u64 + 4 f64); 1.1 appends base_traction.
ENERGY_V10_BYTES = 40


def decode_energy(data):
    """[step, time, translational, rotational, mean_velocity_x, F_x, F_y, F_z]: the base
    traction (format 1.1) is NaN where the file has none (format 1.0, or None)."""
    p = Payload(data)
    sample = [p.u64()] + [p.f64() for _ in range(4)]
    traction = p.option(lambda: p.fixed("d", 3)) if len(data) > ENERGY_V10_BYTES else None
    return sample + list(traction if traction is not None else [math.nan] * 3)


def decode_checkpoint(data):
    """Checkpoint as a dict: step, time, backend and the full f64 state (positions (N,3),
    orientations (N,4) as [x, y, z, w], velocities, angular_velocities) with the tangential
    springs as arrays i (K,), j (K,) (partner codes, as in ContactFrame) and xi (K,3); the
    engine's opaque state is skipped."""
    p = Payload(data)
    ck = {"step": p.u64(), "time": p.f64(), "backend": p.string()}
    ck["positions"] = p.array("f8", 3)
    ck["orientations"] = p.array("f8", 4)
    ck["velocities"] = p.array("f8", 3)
    ck["angular_velocities"] = p.array("f8", 3)
    # Each spring is {i: u32, j: u32, xi: [f64; 3]}: 32 bytes, read as one record array.
    n = p.u64()
    springs = np.frombuffer(p.take(32 * n), dtype=np.dtype([("i", "<u4"), ("j", "<u4"), ("xi", "<f8", 3)]))
    ck["springs"] = {"i": springs["i"].copy(), "j": springs["j"].copy(), "xi": springs["xi"].copy()}
    return ck


def read_checkpoints(path):
    """The checkpoints of a trajectory file, in file order (each as `decode_checkpoint`
    returns it). Separate from `read`, which leaves them out: a checkpoint holds twice the
    bytes of a particle frame and only a resume or an exact restart needs it."""
    with open(path, "rb") as f:
        for channel, message in messages(f):
            if channel.topic == "/checkpoint":
                yield decode_checkpoint(message.data)


REGIMES = ["Arrested", "Steady", "Accelerating", "Undetermined", "Relaxing"]


def decode_run_end(data):
    """RunEnd as a dict: step, time, reason (with blowup details for a BlowUp), regime,
    regime_detail, wall_seconds and statistics (None in format 1.0)."""
    p = Payload(data)
    end = {"step": p.u64(), "time": p.f64()}
    tag = p.u32()
    if tag == 0:
        end["reason"] = "Completed"
    elif tag == 1:
        end["reason"] = "Interrupted"
    elif tag == 2:
        end["reason"] = "BlowUp"
        end["blowup"] = {"step": p.u64(), "particle": p.u32(), "message": p.string()}
    else:
        raise ValueError(f"run end: end reason tag {tag} is past the 3 known (Completed, Interrupted, BlowUp)")
    regime = p.u32()
    if regime >= len(REGIMES):
        raise ValueError(f"run end: regime tag {regime} is past the {len(REGIMES)} known ({', '.join(REGIMES)})")
    end["regime"] = REGIMES[regime]
    end["regime_detail"] = p.string()
    end["wall_seconds"] = p.f64()
    # Format 1.1 appends the statistics; a 1.0 payload ends here.
    end["statistics"] = p.option(lambda: decode_statistics(p)) if p.pos < len(data) else None
    return end


ESTIMATES = ["acceleration", "velocity_slope", "traction_ratio", "kinetic_energy_trend",
             "mean_velocity_x", "kinetic_energy"]


def decode_statistics(p):
    """RegimeStatistics (format 1.1, with the plateau test of 1.2) as a dict; each estimate
    is {value, error}."""
    st = {"window": p.fixed("d", 2), "steady_start": p.option(p.f64),
          "averaging_window": p.option(lambda: p.fixed("d", 2))}
    for name in ESTIMATES:
        st[name] = {"value": p.f64(), "error": p.f64()}
    st["correlation_time"] = p.f64()
    st["blocks"] = p.u32()
    # Format 1.2 appends the plateau test; a 1.1 payload ends here.
    st["plateau"] = p.option(lambda: decode_plateau(p)) if p.pos < len(p.data) else None
    return st


def decode_plateau(p):
    """PlateauTest (format 1.2) as a dict."""
    estimate = lambda: {"value": p.f64(), "error": p.f64()}
    pt = {"drift_tolerance": p.f64(), "transient_end": p.option(p.f64),
          "velocity_drift": estimate(), "kinetic_energy_drift": estimate()}

    def approach():
        a = {"plateau": estimate()}
        for name in ["amplitude", "relaxation_time", "origin", "steady_by"]:
            a[name] = p.f64()
        return a
    pt["approach"] = p.option(approach)
    return pt


def read(path):
    """Reads a whole trajectory file.

    Returns a dict with
      header: dict of the RunHeader fields,
      steps (F,), times (F,), positions (F,N,3), orientations (F,N,4) as [x, y, z, w],
      velocities (F,N,3), angular_velocities (F,N,3): the particle frames;
      contacts: dict of steps (C,), times (C,) and lists of C arrays i, j (partner codes),
        force (M,3), point (M,3);
      energy: dict of steps, times, translational, rotational, mean_velocity_x arrays and
        base_traction (E,3) (NaN rows where the file has none: format 1.0);
      run_end: dict or None;
      cut_short: None, or why reading stopped early (a killed run's unfinished chunk).
    """
    header = None
    frames = []
    contacts = []
    energy = []
    run_end = None
    cut_short = None
    with open(path, "rb") as f:
        try:
            for channel, message in messages(f):
                if channel.message_encoding != ENCODING:
                    raise ValueError(f"{path}: channel {channel.topic} has encoding {channel.message_encoding}")
                try:
                    if channel.topic == "/header":
                        header = decode_header(message.data)
                    elif channel.topic == "/particles":
                        frames.append(decode_particles(message.data))
                    elif channel.topic == "/contacts":
                        contacts.append(decode_contacts(message.data))
                    elif channel.topic == "/energy":
                        energy.append(decode_energy(message.data))
                    elif channel.topic == "/run_end":
                        run_end = decode_run_end(message.data)
                except ValueError as e:
                    # The decoders know the payload, not where it came from.
                    raise ValueError(f"{path}: {channel.topic} message at log time "
                                     f"{message.log_time} ns: {e}") from None
        except McapError as e:
            # A killed run ends in an unfinished chunk: keep what came before it.
            if header is None:
                raise
            cut_short = f"{type(e).__name__}: {e}"
            print(f"{path}: warning: the file ends early (killed run?), read up to t = "
                  f"{frames[-1][1] if frames else 0.0} ({cut_short})", file=sys.stderr)
    if header is None:
        raise ValueError(f"{path}: no run header message")
    n = len(header["particle_species"])

    def stack(k, width):
        if not frames:
            return np.zeros((0, n, width), dtype=np.float32)
        return np.stack([fr[k] for fr in frames]).reshape((len(frames), n, width))

    e = np.array(energy, dtype=np.float64).reshape((len(energy), 8))
    return {
        "header": header,
        "steps": np.array([fr[0] for fr in frames], dtype=np.uint64),
        "times": np.array([fr[1] for fr in frames], dtype=np.float64),
        "positions": stack(2, 3),
        "orientations": stack(3, 4),
        "velocities": stack(4, 3),
        "angular_velocities": stack(5, 3),
        "contacts": {
            "steps": np.array([c[0] for c in contacts], dtype=np.uint64),
            "times": np.array([c[1] for c in contacts], dtype=np.float64),
            "i": [c[2] for c in contacts],
            "j": [c[3] for c in contacts],
            "force": [c[4] for c in contacts],
            "point": [c[5] for c in contacts],
        },
        "energy": {
            "steps": e[:, 0].astype(np.uint64),
            "times": e[:, 1],
            "translational": e[:, 2],
            "rotational": e[:, 3],
            "mean_velocity_x": e[:, 4],
            "base_traction": e[:, 5:8],
        },
        "run_end": run_end,
        "cut_short": cut_short,
    }


def digest(t):
    """JSON-ready summary: header scalars, counts, float64 sums and first values of arrays."""
    h = t["header"]
    c = t["contacts"]

    def total(arrays):
        return float(sum(np.asarray(a, dtype=np.float64).sum() for a in arrays))

    return {
        "header": {
            "format_major": h["format_major"],
            "format_minor": h["format_minor"],
            "software_version": h["software_version"],
            "run_id": h["run_id"],
            "part": h["part"],
            "scene_text": h["scene_text"],
            "units": h["units"],
            "box_size": h["box_size"],
            "periodic": h["periodic"],
            "gravity": h["gravity"],
            "dt": h["dt"],
            "seed": h["seed"],
            "mu": h["contact_law"]["mu"],
            "species": h["species"],
            "particle_count": len(h["particle_species"]),
            "particle_species_sum": int(h["particle_species"].sum()),
            "base_count": len(h["base_radii"]),
            "base_radii_sum": float(h["base_radii"].astype(np.float64).sum()),
            "wall_y": h["wall_y"],
            "particle_interval": h["particle_interval"],
            "contact_interval": h["contact_interval"],
        },
        "frames": len(t["steps"]),
        "steps": [int(s) for s in t["steps"]],
        "times": [float(x) for x in t["times"]],
        "positions_shape": list(t["positions"].shape),
        "positions_sum": total([t["positions"]]),
        "orientations_sum": total([t["orientations"]]),
        "velocities_sum": total([t["velocities"]]),
        "angular_velocities_sum": total([t["angular_velocities"]]),
        "first_position": [float(x) for x in t["positions"][0, 0]] if t["positions"].size else None,
        "last_orientation": [float(x) for x in t["orientations"][-1, -1]] if t["orientations"].size else None,
        "contact_frames": len(c["steps"]),
        "contact_steps": [int(s) for s in c["steps"]],
        "contact_counts": [len(i) for i in c["i"]],
        "contact_i_sum": int(sum(int(i.astype(np.uint64).sum()) for i in c["i"])),
        "contact_j_first": [int(j[0]) for j in c["j"] if len(j)],
        "contact_force_sum": total(c["force"]),
        "contact_point_sum": total(c["point"]),
        "energy_count": len(t["energy"]["steps"]),
        "energy_translational_sum": float(t["energy"]["translational"].sum()),
        "energy_traction_count": int(np.isfinite(t["energy"]["base_traction"][:, 0]).sum()),
        "energy_traction_sum": [float(x) for x in np.nansum(t["energy"]["base_traction"], axis=0)],
        "run_end": t["run_end"],
        "cut_short": t["cut_short"] is not None,
    }


def main(argv):
    """The command line (module docstring): prints the summary, or the digest as JSON with
    --json; returns the exit status (2 for a wrong argument list)."""
    args = [a for a in argv if a != "--json"]
    if len(args) != 1:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    t = read(args[0])
    d = digest(t)
    if "--json" in argv:
        print(json.dumps(d))
        return 0
    h = d["header"]
    print(f"{args[0]}: chute trajectory format {h['format_major']}.{h['format_minor']}, "
          f"written by {h['software_version']}")
    print(f"  run {h['run_id']} part {h['part']}, {h['particle_count']} particles, "
          f"{h['base_count']} base spheres, box {h['box_size']}, dt {h['dt']}")
    if d["frames"]:
        print(f"  {d['frames']} particle frames, t = {d['times'][0]} .. {d['times'][-1]}")
    else:
        print("  no particle frames")
    print(f"  {d['contact_frames']} contact frames, {sum(d['contact_counts'])} contacts in all")
    print(f"  {d['energy_count']} energy samples, {d['energy_traction_count']} with the base traction")
    traction = t["energy"]["base_traction"]
    if d["energy_traction_count"]:
        last = traction[np.isfinite(traction[:, 0])][-1]
        print(f"  last base traction F = ({last[0]:.6g}, {last[1]:.6g}, {last[2]:.6g})")
    end = d["run_end"]
    print(f"  run end: {end['reason']} at step {end['step']}, regime {end['regime']}" if end else "  no run end")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
