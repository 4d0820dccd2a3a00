"""The parts of a long study: wall time, child CPU time and load of each part, kept in a
JSON file that is rewritten every 30 s, so that a killed part keeps its time (used by
scripts/study.py)."""

import json
import os
import platform
import resource
import threading
import time
from datetime import datetime, timezone
from pathlib import Path


def elapsed(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"


class Ledger:
    """The parts of a study: start, wall seconds, child CPU seconds and the load average,
    rewritten every 30 s so that a killed part keeps its time."""

    def __init__(self, path: Path):
        self.path = path
        self.parts = json.loads(path.read_text())["parts"] if path.exists() else []
        self.t0 = time.monotonic()
        self.loads = []
        self.part = {"started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                     "wall_s": 0.0, "cpu_s": 0.0, "load": None}
        self.parts.append(self.part)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.beat, daemon=True)
        self.thread.start()

    def update(self):
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        self.loads.append(os.getloadavg()[0])
        self.part.update(wall_s=time.monotonic() - self.t0, cpu_s=usage.ru_utime + usage.ru_stime,
                         load=sum(self.loads) / len(self.loads))
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"parts": self.parts}, indent=1))
        tmp.replace(self.path)

    def beat(self):
        while not self.stop.wait(30.0):
            self.update()

    def close(self):
        self.stop.set()
        self.update()

    def totals(self) -> dict:
        return {"parts": len(self.parts), "wall_s": sum(p["wall_s"] for p in self.parts),
                "cpu_s": sum(p["cpu_s"] for p in self.parts),
                "load": max((p["load"] or 0) for p in self.parts)}

    def machine_text(self) -> str:
        """The machine, the summed wall and CPU time and the load, in one line."""
        cpu = "unknown CPU"
        try:
            for line in Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
        except OSError:
            pass
        t = self.totals()
        return (f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}); wall time {elapsed(t['wall_s'])} "
                f"in {t['parts']} part(s), {t['cpu_s'] / 3600:.2f} core-hours of child CPU time, "
                f"load average (1 min, mean over each part, the highest part) {t['load']:.2f}")
