"""The diagnostics checks' logic: hysteresis and the dashboard-process CPU sampler, with a fake
clock (and, for the sampler, a fake process whose readings are given; one test uses the real one)."""

import importlib.util
import sys
import threading
import time

import pytest
from helpers import ROOT


def load(name):
    spec = importlib.util.spec_from_file_location(f"diagnostics_{name}", ROOT / "packages" / "diagnostics" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


checks, cpu = load("checks"), load("cpu")


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def run(hysteresis, clock, statuses, step=1.0):
    """Evaluate one check with these measured statuses, ``step`` s apart: the shown statuses."""
    shown = []
    for status in statuses:
        shown.append(hysteresis.apply([{"id": "c", "status": status, "message": "m"}])[0]["status"])
        clock.t += step
    return shown


def test_a_flapping_check_keeps_its_state():
    clock = Clock()
    h = checks.Hysteresis(5, clock=clock)
    # the reading, once a second: ok, fail, fail, fail, fail, ok, fail, ...
    assert run(h, clock, ["ok", "fail", "fail", "fail", "fail", "ok", "fail", "fail", "ok"]) == ["ok"] * 9


def test_a_change_that_holds_is_shown_after_the_hold():
    clock = Clock()
    h = checks.Hysteresis(5, clock=clock)
    assert run(h, clock, ["ok"] + ["fail"] * 7) == ["ok"] * 6 + ["fail"] * 2  # fail since t=1, shown at t=6
    assert run(h, clock, ["ok"] * 4 + ["fail"]) == ["fail"] * 5  # and back only after it held too


def test_the_held_check_says_what_it_measures_now():
    clock = Clock()
    h = checks.Hysteresis(5, clock=clock)
    h.apply([{"id": "c", "status": "ok", "message": ""}])
    c = h.apply([{"id": "c", "status": "fail", "message": "ms"}])[0]
    assert c["status"] == "ok" and c["message"] == "ms; now fail, shown after 5 s"


def test_first_data_is_shown_at_once_and_hold_follows_the_live_setting():
    clock = Clock()
    hold = {"s": 5}
    h = checks.Hysteresis(lambda: hold["s"], clock=clock)
    assert run(h, clock, ["unknown", "ok", "fail"]) == ["unknown", "ok", "ok"]
    hold["s"] = 0
    assert run(h, clock, ["fail", "ok"]) == ["fail", "ok"]


class FakeProcess:
    pid = 4242

    def __init__(self, readings):
        self.readings = list(readings)
        self.calls = 0

    def cpu_percent(self, interval):
        assert interval is None
        self.calls += 1
        return self.readings.pop(0)


def test_process_cpu_is_unknown_until_a_whole_interval_and_then_sampled_once_per_interval():
    clock = Clock()
    proc = FakeProcess([0.0, 3.5, 7.25])  # psutil's first call always reads 0.0: it is not a sample
    sampler = cpu.ProcessCpu(interval_s=2.0, process=proc, clock=clock)
    assert sampler.percent() is None
    clock.t += 1.0
    assert sampler.percent() is None and proc.calls == 1  # a short interval is not measured at all
    clock.t += 1.0
    assert sampler.percent() == 3.5
    clock.t += 0.5
    assert sampler.percent() == 3.5 and proc.calls == 2  # polled often: the interval stays 2 s
    clock.t += 1.5
    assert sampler.percent() == 7.2 and sampler.pid == 4242


def test_process_cpu_measures_this_process_not_the_host():
    sampler = cpu.ProcessCpu(interval_s=0.5)
    cpu0, wall0 = time.process_time(), time.monotonic()
    stop = wall0 + 0.7
    spin = threading.Thread(target=lambda: [None for _ in iter(lambda: time.monotonic() > stop, True)])
    spin.start()
    spin.join()
    busy = sampler.percent()
    ours = (time.process_time() - cpu0) / (time.monotonic() - wall0) * 100  # this process's own CPU time
    assert busy is not None and ours > 5 and abs(busy - ours) < max(10, ours * 0.3), (busy, ours)
    cpu1, wall1 = time.process_time(), time.monotonic()
    time.sleep(0.6)
    idle = sampler.percent()
    # this thread idles; the process's other threads (earlier tests' servers) may not: the
    # reading must follow this process's own CPU time, whatever the host does
    ours = (time.process_time() - cpu1) / (time.monotonic() - wall1) * 100
    assert idle is not None and abs(idle - ours) < max(10, ours * 0.3), (idle, ours)


def test_the_cpu_check_names_the_dashboard_process():
    class S:
        pass

    out = checks.evaluate(S(), {"host": {"disk": {"percent": 10}}}, [], [], [], process_cpu=98.0, pid=7)
    check = next(c for c in out if c["id"] == "dashboard.cpu")
    assert check["name"] == "Dashboard process CPU" and check["status"] == "fail"
    assert "dashboard process (pid 7)" in check["message"] and "not the whole host" in check["message"]


