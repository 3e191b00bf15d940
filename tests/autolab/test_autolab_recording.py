"""An episode's rerun recording: camera frames as they came (JPEG, not re-encoded), poses on the
map, commands, metrics and lighting on one timeline; the file passes the matching `rerun rrd
verify`. The link is a stand-in here (the recording subscribes to its camera stream); the
end-to-end test (test_autolab_metrics_api.py) records real robots."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml
from helpers import ROOT

sys.path.insert(0, str(ROOT / "packages"))
from autolab import recording  # noqa: E402  (a package module, for its logic)

RERUN = Path(sys.executable).parent.parent / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / \
    "site-packages" / "rerun_cli" / "rerun"


@pytest.fixture(autouse=True)
def no_analytics(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # rerun's analytics config lives there


class Link:
    def __init__(self, name):
        self.name, self.callbacks = name, []

    def subscribe(self, stream, callback):
        assert stream == recording.CAMERA
        self.callbacks.append(callback)

    def unsubscribe(self, stream, callback):
        self.callbacks.remove(callback)

    def clock_offset(self):
        return 0.0


def jpeg(k: int) -> bytes:
    image = np.random.default_rng(k).integers(0, 255, (120, 160, 3), dtype=np.uint8)  # noise: JPEG and LZ4 keep its size
    return cv2.imencode(".jpg", image)[1].tobytes()


def rrd_verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120,
                          env={"HOME": str(path.parent), "PATH": "/usr/bin:/bin"})


def test_an_episode_recording_holds_every_frame_and_passes_rrd_verify(tmp_path):
    links = [Link("duckiebot"), Link("duckiebot2")]
    t0 = time.time()
    frames = [jpeg(k) for k in range(30)]
    with recording.EpisodeRecording(tmp_path, links, t0, job_id=1, index=1) as rec:
        for k, data in enumerate(frames):
            for link in links:
                for callback in link.callbacks:
                    callback(SimpleNamespace(stamp=t0 + k / 15, payload=data))
        early = SimpleNamespace(stamp=t0 - 1, payload=frames[0])  # before the start: not recorded
        links[0].callbacks[0](early)
    assert all(link.callbacks == [] for link in links)
    assert rec.frames == 60
    loop = yaml.safe_load((ROOT / "robot_agent" / "maps" / "loop.yaml").read_text())
    poses = [{"t": k / 10, "x": 1.2 + 0.02 * k, "y": 0.7488, "yaw": 0.0} for k in range(20)]
    path = rec.finish({"tile_size": loop["tile_size"], "tiles": loop["tiles"]},
                      {"map": "loop", "robots": {"duckiebot": poses, "duckiebot2": poses}},
                      [{"robot": "duckiebot", "at_time": 0.5, "motor_left": 0.3, "motor_right": 0.3}],
                      {"duckiebot": {"t": [0.0, 0.1], "driven_any": [0.0, 0.02]}}, {"duckiebot": [(0.0, 1.0)]})
    assert path == tmp_path / "recording.rrd"
    verified = rrd_verify(path)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    # the JPEG bytes are stored as they came (not decoded, not re-encoded): about the size of the frames
    total = sum(len(f) for f in frames) * 2
    assert total <= path.stat().st_size <= 1.5 * total + 200_000


def test_a_truncated_recording_fails_rrd_verify(tmp_path):
    with recording.EpisodeRecording(tmp_path, [], time.time(), job_id=1, index=1) as rec:
        pass
    path = rec.finish(None, {"map": "loop", "robots": {"duckiebot": [{"t": k / 10, "x": k, "y": 0, "yaw": 0}
                                                                       for k in range(50)]}}, [], None, {})
    data = path.read_bytes()
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(data[: len(data) // 2] + b"\x00garbage")
    assert rrd_verify(broken).returncode != 0
