"""The diagnostics monitor's thread wakes up only when it has something to do: with no new camera
frame (nobody watches a camera, nobody looks at the diagnostics) it looks for one at the history
point's wake-up, once a second, instead of at sample_hz wake-ups of its own (each costs the idle
dashboard ~0.1-0.4 ms of CPU); while frames arrive it samples at sample_hz as before. Counted
against the history points, not the clock, so a loaded machine only makes both fewer."""

import importlib.machinery
import importlib.util
import logging
import sys
import threading
import time
import weakref
from types import SimpleNamespace

from flask import Flask
from helpers import ROOT


def _load_monitor():
    """monitor.py imports its siblings: load the package folder (no __init__) as a package."""
    spec = importlib.machinery.ModuleSpec("diagnostics_wakeups", None, is_package=True)
    spec.submodule_search_locations = [str(ROOT / "packages" / "diagnostics")]
    sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    return (importlib.import_module("diagnostics_wakeups.monitor"),
            importlib.import_module("diagnostics_wakeups.settings"))


monitor_module, settings_module = _load_monitor()


def _run_counting(new_frames: int, seconds: float = 3.6) -> dict:
    pkg = SimpleNamespace(robots=SimpleNamespace(links=[object()]), settings=settings_module.Settings(),
                          log=logging.getLogger("test"))
    monitor = monitor_module.Monitor(pkg)
    counts = {"samples": 0, "points": 0}

    def sample():
        counts["samples"] += 1
        return new_frames

    def point():
        counts["points"] += 1
        return {}

    monitor.sample_illumination, monitor.record_point, monitor.evaluate = sample, point, lambda: []
    app = Flask(__name__)
    thread = threading.Thread(target=monitor._run, args=(weakref.ref(app),), daemon=True)
    thread.start()
    time.sleep(seconds)
    monitor.stop()
    thread.join(5)
    assert not thread.is_alive()
    return counts


def test_without_new_frames_the_monitor_looks_for_one_only_at_the_history_point_s_wake_up():
    counts = _run_counting(new_frames=0)
    assert counts["points"] >= 2, counts
    assert counts["samples"] <= counts["points"] + 1, counts  # sample_hz (2) would be about twice the points


def test_while_frames_arrive_it_samples_at_sample_hz():
    counts = _run_counting(new_frames=1)
    assert counts["points"] >= 2, counts
    assert counts["samples"] >= counts["points"] + 2, counts  # two a second against one point a second
