"""The simulated lab: several robots on one map, start poses in the right lane, collisions,
placement, localization, lights, robots in each other's cameras, streams only while wanted."""

import asyncio
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from robot_agent.backends.base import CAMERA_STREAM, LOCALIZATION_STREAM, TELEMETRY_STREAM
from robot_agent.backends.sim.backend import SimBackend
from robot_agent.backends.sim.camera import Camera
from robot_agent.backends.sim.lab import SimLab
from robot_agent.backends.sim.robot import BODY_BACK, BODY_LENGTH, bodies_overlap, body_corners
from robot_agent.backends.sim.world import LANE_OFFSET, MapError, load_map, parse_map
from robot_agent.streams import StreamHub

NAMES = ["duckiebot", "duckiebot2", "duckiebot3"]


def lab_of(n=3, **kw):
    return SimLab(load_map("loop"), NAMES[:n] if n <= 3 else [f"r{k}" for k in range(n)], **kw)


def lateral(m, x, y, yaw):
    """Signed distance (tile units) from the tile's centre line, left of the heading positive."""
    ts = m.tile_size
    cx, cy = (math.floor(x / ts) + 0.5) * ts, (math.floor(y / ts) + 0.5) * ts
    return (-(x - cx) * math.sin(yaw) + (y - cy) * math.cos(yaw)) / ts


def test_start_poses_are_in_the_right_lane_and_apart():
    m = load_map("loop")
    poses = m.start_poses(3)
    assert poses[0] == m.start
    for x, y, yaw in poses:
        assert m.drivable_at(x, y)
        assert lateral(m, x, y, yaw) == pytest.approx(-LANE_OFFSET) and LANE_OFFSET == 0.22
    assert min(math.dist(a[:2], b[:2]) for k, a in enumerate(poses) for b in poses[k + 1:]) > m.tile_size
    more = load_map("intersections").start_poses(6)  # declared start, then one per straight tile
    assert len({p[:2] for p in more}) == 6
    assert len(m.start_poses(6)) == 6  # the loop's six straight tiles
    with pytest.raises(MapError, match="room for 6 robots"):
        m.start_poses(7)


@pytest.mark.parametrize("starts,problem", [
    ([{"tile": [0, 0], "heading_deg": 0}], r"starts\[0\]: tile \[0, 0\] is not a drivable"),
    ([{"tile": [1], "heading_deg": 0}], r"starts\[0\] must be"), ("nope", "starts must be a list"),
    ([{"tile": [1, 0], "heading_deg": "east"}], r"starts\[0\] must be"),
])
def test_bad_start_poses_are_clear_errors(starts, problem):
    with pytest.raises(MapError, match=problem):
        parse_map({"tiles": [["floor", "straight/E"]], "starts": starts})


def test_bodies_overlap():
    a = body_corners(0, 0, 0)
    assert bodies_overlap(a, body_corners(0.1, 0.05, 1.0))
    assert not bodies_overlap(a, body_corners(BODY_LENGTH + 0.01, 0, 0))
    assert not bodies_overlap(a, body_corners(0.0, 0.2, 0.3))


def lab_face_to_face(gap=0.1):
    lab = lab_of(2)
    x, y, _ = lab.starts["duckiebot"]
    front = BODY_LENGTH - BODY_BACK
    lab.place({"duckiebot": {"x": x, "y": y, "yaw": 0.0},
               "duckiebot2": {"x": x + 2 * front + gap, "y": y, "yaw": math.pi}})
    return lab


def test_a_robot_driving_into_another_stops_at_contact_and_both_are_told():
    lab = lab_face_to_face()
    events = {n: [] for n in lab.names}
    for n in lab.names:
        lab.add_sink(n, lambda name, data, n=n: events[n].append((name, data)))
    other = lab.pose("duckiebot2")
    lab.robots["duckiebot"].set_velocity(0.3, 0.0)
    for _ in range(100):  # 1 s: more than the 10 cm gap at 0.3 m/s
        lab.step(0.01)
    me = lab.robots["duckiebot"].footprint()
    assert not bodies_overlap(me, lab.robots["duckiebot2"].footprint())  # never through it
    assert lab.pose("duckiebot")["x"] > lab.starts["duckiebot"][0] + 0.09  # but it got there
    assert lab.pose("duckiebot2") == other  # and did not push it
    assert lab.collisions("duckiebot") == ["duckiebot2"] and lab.collisions("duckiebot2") == ["duckiebot"]
    hit = [d for name, d in events["duckiebot2"] if name == "collision"]
    assert len(hit) == 1 and hit[0]["contact"] and hit[0]["other"] == "duckiebot" and hit[0]["robot"] == "duckiebot2"
    assert [d["contact"] for name, d in events["duckiebot"] if name == "collision"] == [True]
    lab.robots["duckiebot"].set_velocity(-0.2, 0.0)  # back away: the contact ends, once
    for _ in range(50):
        lab.step(0.01)
    assert lab.collisions("duckiebot") == []
    assert [d["contact"] for name, d in events["duckiebot"] if name == "collision"] == [True, False]


def test_placement_is_checked_as_a_whole_and_nothing_moves_on_error():
    lab = lab_of(3)
    before = {n: lab.pose(n) for n in lab.names}
    a = lab.starts["duckiebot"]
    cases = [
        ({"duckiebot2": {"x": a[0] + 0.05, "y": a[1], "yaw": 0}}, "duckiebot and duckiebot2 would overlap"),
        ({"duckiebot2": {"x": 1.0, "y": 1.0, "yaw": 0}, "nobody": {"x": 1, "y": 1, "yaw": 0}}, "no robot 'nobody'"),
        ({"duckiebot2": {"x": 1.0, "y": 1.0, "yaw": 0}, "duckiebot3": {"x": 99, "y": 1, "yaw": 0}}, "outside the map"),
        ({"duckiebot2": {"x": 1.0, "y": float("nan"), "yaw": 0}}, "finite numbers"),
        ({"duckiebot2": {"x": 1.0}}, "give x, y"), ({}, "poses must be"),
    ]
    for poses, problem in cases:
        with pytest.raises(ValueError, match=problem):
            lab.place(poses)
        assert {n: lab.pose(n) for n in lab.names} == before
    # swapping two robots is fine when checked together (one at a time they would overlap)
    b = lab.pose("duckiebot2")
    lab.place({"duckiebot": b, "duckiebot2": before["duckiebot"]})
    assert lab.pose("duckiebot") == pytest.approx(b) and lab.pose("duckiebot2") == pytest.approx(before["duckiebot"])
    lab.robots["duckiebot"].set_velocity(0.3, 0.2)
    lab.step(0.01)
    placed = lab.reset()
    assert placed["duckiebot"] == pytest.approx(dict(zip("x y yaw".split(), lab.starts["duckiebot"])))
    assert lab.robots["duckiebot"].state.target_left == 0.0  # put down standing still


def test_localization_is_the_truth_plus_seeded_noise_with_its_time():
    exact = lab_of(1)
    pose = exact.localize("duckiebot")
    truth = exact.pose("duckiebot")
    assert {k: pose[k] for k in truth} == truth and pose["frame"] == "map" and pose["t"] == exact.stepped_at
    exact.step(0.01)
    assert exact.localize("duckiebot")["t"] == exact.stepped_at > pose["t"]

    noisy = lab_of(1, seed=3, pose_noise_xy=0.01, pose_noise_yaw=0.02)
    samples = np.array([[p["x"], p["y"], p["yaw"]] for p in (noisy.localize("duckiebot") for _ in range(2000))])
    assert samples.mean(axis=0) == pytest.approx([truth["x"], truth["y"], truth["yaw"]], abs=0.002)
    assert samples.std(axis=0) == pytest.approx([0.01, 0.01, 0.02], rel=0.1)
    again = lab_of(1, seed=3, pose_noise_xy=0.01, pose_noise_yaw=0.02)
    assert again.localize("duckiebot")["x"] == samples[0, 0]  # seeded
    with pytest.raises(ValueError, match="localization noise"):
        lab_of(1, pose_noise_xy=-1)


def test_watching_does_not_change_a_run():
    def run(localize):
        lab = lab_of(2, seed=5, pose_noise_xy=0.01)
        lab.robots["duckiebot"].set_velocity(0.3, 0.5)
        for _ in range(100):
            lab.step(0.01)
            if localize:
                lab.localize("duckiebot")
        return lab.pose("duckiebot")

    assert run(False) == run(True)


def test_lights_are_the_labs_and_every_robot_hears_of_a_change():
    lab = lab_of(3)
    heard = []
    for n in lab.names:
        lab.add_sink(n, lambda name, data, n=n: heard.append((n, name, data["level"])))
    assert lab.lights_state() == {"level": 1.0, "changed_at": 0.0}
    state = lab.set_lights(0.4)
    assert state["level"] == 0.4 and state["changed_at"] > 0 and lab.describe()["lights"] == state
    assert sorted(heard) == [(n, "lights", 0.4) for n in NAMES]
    lab.set_lights(0.4)  # no change, no event
    assert len(heard) == 3
    for bad in (-0.1, 4.5, "bright", True, None):
        with pytest.raises(ValueError, match="level must be a number between 0"):
            lab.set_lights(bad)


def body_pixels(img) -> int:
    """Pixels of a robot body's blue sides (nothing else in the scene is that blue)."""
    b, r = img[:, :, 0].astype(np.int32), img[:, :, 2].astype(np.int32)
    return int(((b > 60) & (b > 1.6 * r)).sum())


def test_a_camera_sees_other_robots_ahead_and_not_behind():
    m = load_map("loop")
    cam = Camera(m)
    x, y, yaw = m.start
    assert body_pixels(cam.render(x, y, yaw)) == 0
    near = body_pixels(cam.render(x, y, yaw, others=[(x + 0.5, y, math.pi / 2)]))  # its side towards us
    far = body_pixels(cam.render(x, y, yaw, others=[(x + 1.5, y, math.pi / 2)]))
    assert near > 4000 and 0 < far < near / 4  # farther is smaller
    assert body_pixels(cam.render(x, y, yaw, others=[(x - 0.5, y, math.pi / 2)])) == 0  # behind
    close = cam.render(x, y, yaw, others=[(x + 0.12, y, 0.3)])  # partly behind the lens: no error
    assert close.shape == (480, 640, 3)


class Subscriber:
    def __init__(self):
        self.frames = []

    def offer(self, stream, frame):
        self.frames.append(stream)


def test_streams_are_produced_only_while_wanted():
    async def scenario():
        backend = SimBackend("duckiebot", fps=30)
        hub = StreamHub()
        await backend.start(hub)
        try:
            await asyncio.sleep(0.4)  # nobody watches: nothing is produced
            viewer = Subscriber()
            for stream in (CAMERA_STREAM, TELEMETRY_STREAM, LOCALIZATION_STREAM):
                hub.subscribe(stream, viewer)
            for _ in range(60):  # frames flow once someone watches (up to 3 s on a loaded machine)
                if viewer.frames.count(CAMERA_STREAM) >= 8 and viewer.frames.count(LOCALIZATION_STREAM) >= 6:
                    break
                await asyncio.sleep(0.05)
            assert viewer.frames.count(CAMERA_STREAM) >= 8 and viewer.frames.count(LOCALIZATION_STREAM) >= 6
            for stream in (CAMERA_STREAM, TELEMETRY_STREAM, LOCALIZATION_STREAM):  # all seen: none before
                assert hub.latest(stream).seq == viewer.frames.count(stream)
            hub.unsubscribe(TELEMETRY_STREAM, viewer)
            hub.unsubscribe(LOCALIZATION_STREAM, viewer)
            hub.unsubscribe(CAMERA_STREAM, viewer)
            await asyncio.sleep(0.1)
            n = viewer.frames.count(CAMERA_STREAM)
            await asyncio.sleep(0.4)
            assert viewer.frames.count(CAMERA_STREAM) == n
            assert hub.latest(CAMERA_STREAM) is not None  # a reader of latest() wants it again (AIDO)
            seq = hub.latest(CAMERA_STREAM).seq
            await asyncio.sleep(0.3)
            assert hub.latest(CAMERA_STREAM).seq > seq
        finally:
            await backend.stop()

    run_in_own_loop(scenario())


def run_in_own_loop(coro):
    """asyncio.run on a thread of its own (a browser test earlier in the session may have left
    an event loop running on this one)."""
    with ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, coro).result(timeout=30)


def test_lab_names_and_addresses():
    from robot_agent.backends.sim.lab_agents import for_robot, robot_names

    assert robot_names("duckiebot", 3, None) == NAMES
    assert robot_names("x", None, "a, b") == ["a", "b"] and robot_names("solo", None, None) == ["solo"]
    for lab, robots, problem in ((0, None, "between 1 and 20"), (None, "a,a", "distinct"), (None, "a,,b", "distinct")):
        with pytest.raises(ValueError, match=problem):
            robot_names("duckiebot", lab, robots)
    assert for_robot("unix:/run/{robot}.sock", "duckiebot2", 1) == "unix:/run/duckiebot2.sock"
    assert for_robot("tcp:127.0.0.1:7000", "duckiebot3", 2) == "tcp:127.0.0.1:7002"
    assert for_robot("tcp:[::1]:7000", "b", 1) == "tcp:[::1]:7001"
    assert for_robot("unix:/run/a.sock", "duckiebot", 0) == "unix:/run/a.sock"
    with pytest.raises(ValueError, match=r"need \{robot\}"):
        for_robot("unix:/run/a.sock", "duckiebot2", 1)
