"""A small robot's memory: the dashboard loads OpenCV and numpy only where they are used
(issue 18; bench/footprint.py measures what that is worth)."""

import importlib.util
import subprocess
import sys

import cv2
import numpy as np
from helpers import ROOT

STARTED = """
import json, sys, tempfile
from dashboard.app import create_app
from dashboard.config import load_config
create_app(load_config(tempfile.mkdtemp(), disabled_packages=["autolab"]))
print(json.dumps(sorted(m for m in ("cv2", "numpy", "duckietown_map") if m in sys.modules)))
"""


def test_a_started_dashboard_without_autolab_has_not_loaded_opencv_or_numpy():
    result = subprocess.run([sys.executable, "-c", STARTED], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]"


def test_camera_downscale_still_works_with_its_own_imports():
    spec = importlib.util.spec_from_file_location("camera_cameras", ROOT / "packages" / "camera" / "cameras.py")
    cameras = sys.modules[spec.name] = importlib.util.module_from_spec(spec)  # dataclasses look it up
    spec.loader.exec_module(cameras)
    frame = cv2.imencode(".jpg", np.full((480, 640, 3), 128, np.uint8))[1].tobytes()
    small = cv2.imdecode(np.frombuffer(cameras.downscale(frame, 160), np.uint8), cv2.IMREAD_COLOR)
    assert small.shape == (120, 160, 3)
    assert cameras.downscale(frame, 1000) == frame  # never scaled up


WITH_AUTOLAB = """
import json, sys, tempfile
from dashboard.app import create_app
from dashboard.config import load_config
app = create_app(load_config(tempfile.mkdtemp()))
from dashboard.state import EXTENSION
assert "autolab" in [p.id for p in app.extensions[EXTENSION].registry.active()], "autolab is not active"
print(json.dumps(sorted(m for m in ("rerun",) if m in sys.modules)))
"""


def test_autolab_loads_rerun_only_when_it_records():
    result = subprocess.run([sys.executable, "-c", WITH_AUTOLAB], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]"
