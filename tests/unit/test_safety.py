"""The agent's safety rules."""

import math

import pytest

from robot_agent.safety import Limits, Safety


def test_validates_and_clamps():
    s = Safety(Limits(max_v=0.5, max_omega=2))
    for bad in [(math.nan, 0), (0, math.inf), ("1", 0), (None, 0), (True, 0)]:
        d = s.command("a", *bad, now=0)
        assert (d.v, d.omega) == (0, 0) and "invalid" in d.held
    d = s.command("a", 9, -9, now=0)
    assert (d.v, d.omega, d.held) == (0.5, -2, None)


def test_acceleration_limited_speed_up_but_immediate_stop():
    s = Safety(Limits(max_accel=1.0))
    s.tick(0.0)
    s.command("a", 0.5, 0, now=0.0)
    assert s.tick(0.1)[0] == pytest.approx(0.1)
    assert s.tick(0.2)[0] == pytest.approx(0.2)
    s.command("a", 0.0, 0, now=0.2)
    assert s.tick(0.21)[0] == 0.0  # slowing down is never delayed


def test_deadman_stops_after_timeout():
    events = []
    s = Safety(Limits(deadman_s=0.5, max_accel=100), on_event=lambda n, d: events.append(n))
    s.tick(0)
    s.command("a", 0.3, 0, now=0)
    assert s.tick(0.4)[0] == pytest.approx(0.3)
    assert s.tick(0.51) == (0.0, 0.0) and events == ["deadman"]


def test_one_driver_at_a_time():
    s = Safety()
    assert s.command("a", 0.2, 0, now=0).held is None
    held = s.command("b", 0.2, 0, now=0.1)
    assert held.held == "a is driving" and (held.v, held.omega) == (0, 0)
    assert s.command("b", 0.2, 0, now=0.7).held is None  # a went quiet: b may drive


def test_link_loss_of_the_driver_stops_at_once():
    s = Safety(Limits(max_accel=100))
    s.tick(0)
    s.command("a", 0.3, 0, now=0)
    s.tick(0.05)
    assert not s.client_lost("b")
    assert s.client_lost("a") and s.state.output == (0.0, 0.0) and s.tick(0.06) == (0.0, 0.0)


def test_estop_latches_until_cleared():
    s = Safety(Limits(max_accel=100))
    s.tick(0)
    s.command("a", 0.3, 0, now=0)
    s.estop("test")
    assert s.tick(0.01) == (0, 0)
    assert s.command("a", 0.3, 0, now=0.02).held == "e-stop is engaged"
    s.clear_estop()
    assert s.tick(0.03) == (0, 0)  # clearing never restarts motion by itself
    assert s.command("a", 0.3, 0, now=0.04).held is None


@pytest.mark.parametrize("deadman", [0, 1.5, -1])
def test_deadman_is_bounded(deadman):
    with pytest.raises(ValueError):
        Limits(deadman_s=deadman)


def test_the_deadman_fires_on_its_own_thread_without_any_event_loop():
    """The control loop is a thread of its own: with no asyncio loop running at all (as if the
    link's loop were stuck), the output still goes to zero one deadman after the last command."""
    import threading
    import time

    from robot_agent.agent import ControlLoop

    class Recorder:
        def __init__(self):
            self.applied: list[tuple[float, float, float]] = []
            self.lock = threading.Lock()

        def apply_velocity(self, v, omega):
            with self.lock:
                self.applied.append((time.monotonic(), v, omega))

    backend = Recorder()
    s = Safety(Limits(deadman_s=0.2, max_accel=100))
    loop = ControlLoop(s, backend)
    loop.start()
    try:
        commanded = time.monotonic()
        s.command("a", 0.3, 0, now=commanded)
        time.sleep(0.5)
    finally:
        loop.stop()
    moving = [t for t, v, _ in backend.applied if v > 0]
    stopped = [t for t, v, _ in backend.applied if v == 0 and t > commanded + 0.05]
    assert moving and stopped
    assert stopped[0] - commanded < 0.2 + 0.05  # the deadman, plus at most a tick or two
    assert all(v == 0 for t, v, _ in backend.applied if t > stopped[0])
