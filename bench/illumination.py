#!/usr/bin/env python3
"""Cost of the illumination analysis per sampled frame (reduced grayscale decode + metrics), on
640x480 simulator JPEGs at q80 and q95. Prints median, p10-p90 and max over N runs."""

import importlib.util
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
spec = importlib.util.spec_from_file_location("illumination", ROOT / "packages" / "diagnostics" / "illumination.py")
illumination = importlib.util.module_from_spec(spec)
sys.modules["illumination"] = illumination
spec.loader.exec_module(illumination)

from robot_agent.backends.sim.camera import Camera  # noqa: E402
from robot_agent.backends.sim.world import load_map  # noqa: E402

N = 500
m = load_map("loop")
cam = Camera(m)
out = {"date": time.strftime("%Y-%m-%d", time.gmtime()), "machine": platform.platform(), "runs": N, "cases": []}
for quality in (80, 95):
    cam.quality = quality
    frames = [cam.jpeg(cam.render(m.start[0] + 0.01 * i, m.start[1], m.start[2] + 0.02 * i)) for i in range(20)]
    times = []
    for i in range(N):
        t = time.perf_counter()
        illumination.analyse_jpeg(frames[i % len(frames)])
        times.append((time.perf_counter() - t) * 1000)
    times.sort()
    out["cases"].append({"jpeg_quality": quality, "bytes": len(frames[0]),
                         "median_ms": round(statistics.median(times), 3),
                         "p10_ms": round(times[int(0.1 * N)], 3), "p90_ms": round(times[int(0.9 * N)], 3),
                         "max_ms": round(times[-1], 3)})
print(json.dumps(out, indent=2))
