"""Illumination verdicts on simulator frames and on synthetic sequences."""

import importlib.util
import sys

import cv2
import numpy as np
import pytest
from helpers import ROOT

from robot_agent.backends.sim.camera import Camera
from robot_agent.backends.sim.world import load_map

# the diagnostics package is not loaded as a package yet (issue 5): its analysis module alone
_spec = importlib.util.spec_from_file_location("diagnostics_illumination",
                                               ROOT / "packages" / "diagnostics" / "illumination.py")
illumination = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = illumination
_spec.loader.exec_module(illumination)


def jpeg(img):
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()


def verdict_of(frames):
    mon = illumination.IlluminationMonitor()
    for i, f in enumerate(frames):
        mon.add(illumination.analyse_jpeg(f, stamp=i))
    return mon.verdict()


@pytest.mark.parametrize("room,expected", [(0.15, "too_dark"), (0.3, "too_dark"), (1.0, "ok"), (1.4, "ok"),
                                           (3.0, "too_bright")])
def test_simulator_frames_at_several_room_illuminations(room, expected):
    m = load_map("loop")
    cam = Camera(m)
    x, y, yaw = m.start
    frames = [cam.jpeg(cam.render(x, y, yaw, illumination=room)) for _ in range(6)]
    assert verdict_of(frames)["verdict"] == expected


def test_synthetic_dark_bright_clipped_flickering_and_steady():
    h, w = 480, 640
    flat = lambda v: np.full((h, w, 3), v, np.uint8)  # noqa: E731
    assert verdict_of([jpeg(flat(10))] * 6)["verdict"] == "too_dark"
    assert verdict_of([jpeg(flat(245))] * 6)["verdict"] == "too_bright"
    clipped = flat(110)
    clipped[: h * 2 // 5] = 255  # a blown-out window: mean fine, 40 % clipped
    v = verdict_of([jpeg(clipped)] * 6)
    assert v["verdict"] == "too_bright" and v["over"] > 0.35 and v["mean"] < 200
    crushed = flat(150)
    crushed[: h * 3 // 5] = 0  # deep shadow over most of the view
    assert verdict_of([jpeg(crushed)] * 6)["verdict"] == "too_dark"
    flicker = [jpeg(flat(70 if i % 2 else 170)) for i in range(12)]
    assert verdict_of(flicker)["verdict"] == "unstable"
    rng = np.random.default_rng(0)
    steady = [jpeg(np.clip(flat(120).astype(int) + rng.integers(-4, 5, (h, w, 3)), 0, 255).astype(np.uint8))
              for _ in range(12)]
    v = verdict_of(steady)
    assert v["verdict"] == "ok" and v["stability_std"] < 2 and abs(sum(v["histogram"]) - 1) < 1e-3


def test_bad_input():
    with pytest.raises(ValueError):
        illumination.analyse_jpeg(b"not a jpeg")
    assert illumination.IlluminationMonitor().verdict()["verdict"] == "unknown"
