"""Metrics of a job from its stored trajectories, the scores, the ranking and the repeatability
tables, on hand-computed drives on the loop map (docs/metrics.md's worked examples)."""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path

import pytest
import yaml
from helpers import ROOT

sys.path.insert(0, str(ROOT / "packages"))
from autolab import compare, definitions, metrics_service  # noqa: E402  (package modules, for their logic)

LOOP = yaml.safe_load((ROOT / "robot_agent" / "maps" / "loop.yaml").read_text()) | {"name": "loop"}
LANE_Y = 0.7488  # the eastbound lane's centre line on the loop's bottom row


def drive(offset: float, seconds: float = 4.0, rate: float = 10.0, speed: float = 0.2) -> list[dict]:
    """Eastbound at 0.2 m/s from x = 1.2 m, ``offset`` metres left of the lane centre."""
    n = int(round(seconds * rate))
    return [{"t": k / rate, "x": 1.2 + speed * k / rate, "y": LANE_Y + offset, "yaw": 0.0} for k in range(n + 1)]


def parked() -> list[dict]:
    return [{"t": k / 10, "x": 2.0475, "y": 2.1762, "yaw": math.pi} for k in range(41)]


class Store:
    """The two reads JobMetrics makes of the package's tables (the real Store is SQL over them)."""

    def __init__(self):
        self.jobs, self.rows = {}, {}

    def job(self, job_id, full=False):
        return self.jobs[job_id]

    def episodes(self, job_id):
        return self.rows[job_id]


def add_job(store: Store, jobs_dir: Path, job_id: int, offsets: list[float], states=None, ego="duckiebot",
            experiment="lf-passive") -> None:
    definition = definitions.load_all([definitions.BUNDLED_DIR])[experiment].model_dump(mode="json")
    store.jobs[job_id] = {"id": job_id, "definition": definition}
    folder = jobs_dir / str(job_id)
    folder.mkdir(parents=True)
    (folder / "map.json").write_text(json.dumps(LOOP))
    store.rows[job_id] = []
    for index, offset in enumerate(offsets, 1):
        episode = folder / f"episode-{index}"
        episode.mkdir()
        others = [r for r in ("duckiebot", "duckiebot2", "duckiebot3") if r != ego]
        robots = {ego: drive(offset), **{r: parked() for r in others}}
        (episode / "trajectory.json").write_text(json.dumps({"map": "loop", "frame": "map", "robots": robots}))
        state = (states or {}).get(index, "completed")
        store.rows[job_id].append({"idx": index, "state": state, "folder": str(episode),
                                   "robots": {"ego": ego, "parked1": others[0], "parked2": others[1]}})


@pytest.fixture
def lab(tmp_path):
    store = Store()
    return store, tmp_path, metrics_service.JobMetrics(store, tmp_path, lambda: None)


def test_a_robots_metrics_are_the_worked_examples():
    m = metrics_service.maps.parse_map(LOOP, "loop")
    centred = metrics_service.robot_metrics(m, drive(0.0))
    assert centred["survival_time"] == pytest.approx(4.0)
    assert centred["driven_any"] == pytest.approx(0.8)
    assert centred["driven_lanedir_consec"] == pytest.approx(0.8)
    assert centred["deviation-center-line"] == pytest.approx(0.0, abs=1e-9)
    assert centred["mpd"] == pytest.approx(0.0, abs=1e-9) and centred["mod"] == pytest.approx(0.0, abs=1e-9)
    left = metrics_service.robot_metrics(m, drive(0.05))
    assert left["deviation-center-line"] == pytest.approx(0.2)  # 0.05 m x 40 steps x 0.1 s
    assert left["mpd"] == pytest.approx(0.05) and left["mod"] == pytest.approx(0.0, abs=1e-9)
    standing = metrics_service.robot_metrics(m, parked())  # parked in the top row's westbound lane
    assert standing["driven_any"] == pytest.approx(0.0) and standing["survival_time"] == pytest.approx(4.0)
    assert metrics_service.robot_metrics(m, drive(0.0)[:1]) == dict.fromkeys(metrics_service.KEYS)


def test_job_metrics_summarise_the_active_robot_over_completed_episodes(lab):
    store, jobs_dir, metrics = lab
    add_job(store, jobs_dir, 1, [0.0, 0.02, 0.04, 0.10], states={4: "invalidated"})
    view = metrics.job(1)
    assert [e["index"] for e in view["episodes"]] == [1, 2, 3, 4]
    assert set(view["episodes"][0]["robot"]) == {"duckiebot", "duckiebot2", "duckiebot3"}
    assert view["episodes"][1]["robot"]["duckiebot"]["mpd"] == pytest.approx(0.02)
    mpd = view["summary"]["mpd"]
    assert mpd["n"] == 3  # the invalidated episode and the parked robots are not counted
    assert mpd["mean"] == pytest.approx(0.02) and mpd["std"] == pytest.approx(0.02)  # sample std of 0, 2, 4 cm
    assert view["summary"]["survival_time"] == {"mean": pytest.approx(4.0), "std": pytest.approx(0.0), "n": 3}
    # lf-passive scores driven_lanedir_consec (higher, 0.62) by its median
    assert [(s["metric"], s["direction"], s["value"]) for s in view["scores"]][0] == \
        ("driven_lanedir_consec", "higher", pytest.approx(0.8))
    assert view["active"] == ["duckiebot"] and view["units"]["mod"] == "deg"
    cache = json.loads((jobs_dir / "1" / "episode-2" / "metrics.json").read_text())
    assert cache["robots"]["duckiebot"]["mpd"] == pytest.approx(0.02)


def test_metrics_are_recomputed_when_the_trajectory_changes_and_missing_data_is_none(lab):
    store, jobs_dir, metrics = lab
    add_job(store, jobs_dir, 1, [0.0])
    episode = store.rows[1][0]
    assert metrics.episode(1, episode)["duckiebot"]["mpd"] == pytest.approx(0.0, abs=1e-9)
    path = Path(episode["folder"]) / "trajectory.json"
    traj = json.loads(path.read_text())
    traj["robots"]["duckiebot"] = drive(0.03)
    path.write_text(json.dumps(traj))
    assert metrics.episode(1, episode)["duckiebot"]["mpd"] == pytest.approx(0.03)
    path.unlink()
    assert metrics.episode(1, episode) is None
    (jobs_dir / "1" / "map.json").unlink()  # no map of the job and the lab's is another
    path.write_text(json.dumps(traj))
    (Path(episode["folder"]) / "metrics.json").unlink()
    assert metrics.episode(1, episode) is None


def test_without_scoring_rules_the_aido_scores_apply():
    experiment = definitions.load_all([definitions.BUNDLED_DIR])["lf-loop"].model_copy(update={"scoring": []})
    rules = metrics_service.scoring(experiment, 0.585)
    assert [r["metric"] for r in rules] == ["driven_lanedir_consec", "survival_time", "deviation-center-line",
                                            "in-drivable-lane"]
    assert rules[2]["tolerance"] == pytest.approx(0.00585) and rules[2]["direction"] == "lower"
    values = metrics_service.scores(rules, [{"driven_lanedir_consec": 1.0}, {"driven_lanedir_consec": 3.0}])
    assert values[0]["value"] == pytest.approx(2.0) and values[1]["value"] is None


def test_ranking_is_a_lexicographic_semiorder():
    rules = [{"metric": "driven_lanedir_consec", "direction": "higher", "tolerance": 0.62, "statistic": "median"},
             {"metric": "survival_time", "direction": "higher", "tolerance": 2.0, "statistic": "median"}]

    def scored(distance, survival):
        return [{**rules[0], "value": distance}, {**rules[1], "value": survival}]

    # docs/metrics.md: A 5.0 m / 60 s, B 5.5 m / 50 s, C 6.0 m / 30 s beat each other in a cycle
    cycle = metrics_service.ranking({"A": scored(5.0, 60), "B": scored(5.5, 50), "C": scored(6.0, 30)})
    assert [r["rank"] for r in cycle] == [1, 1, 1]
    ranked = metrics_service.ranking({"A": scored(5.0, 60), "B": scored(5.5, 50), "D": scored(None, 60)})
    assert [(r["job"], r["rank"]) for r in ranked] == [("A", 1), ("B", 2), ("D", 3)]
    assert ranked[2]["scores"]["driven_lanedir_consec"] is None


def test_repeatability_tables_like_the_thesis(lab):
    store, jobs_dir, metrics = lab
    add_job(store, jobs_dir, 1, [0.0, 0.02, 0.04])  # one robot, three repetitions
    add_job(store, jobs_dir, 2, [0.06, 0.08], ego="duckiebot2")  # the same agent on another robot
    jobs = [({"id": i, "experiment": "lf-passive", "agent": "forward", "map": "loop"}, metrics.job(i)) for i in (1, 2)]
    table = compare.repeatability(jobs)
    same = table["tables"]["same_robot"]
    assert [(r["group"], r["n"]) for r in same] == [({"job": 1, "robot": "duckiebot"}, 3),
                                                    ({"job": 2, "robot": "duckiebot2"}, 2)]
    assert same[0]["metrics"]["mpd"]["mean"] == pytest.approx(0.02)
    robots = table["tables"]["robots"]
    assert [r["group"]["robot"] for r in robots] == ["duckiebot", "duckiebot2", "all"]
    assert robots[-1]["n"] == 5 and robots[-1]["metrics"]["mpd"]["mean"] == pytest.approx(0.04)
    assert robots[-1]["metrics"]["mpd"]["std"] == pytest.approx(math.sqrt(10) / 100)  # 0, 2, ..., 8 cm
    assert [r["group"]["lab"] for r in table["tables"]["labs"]] == ["loop"]  # one lab: no pooled row
    # equal distance and survival; job 2 drove 6-8 cm off the centre, job 1 0-4 cm: job 1 first
    assert [(r["job"], r["rank"]) for r in table["ranking"]] == [("1", 1), ("2", 2)]
    rows = list(csv.reader(io.StringIO(compare.to_csv(table))))
    assert rows[0][:5] == ["table", "group", "n", "survival_time mean (s)", "survival_time std (s)"]
    assert "mpd mean (m)" in rows[0] and "mod std (deg)" in rows[0]
    assert [r[:3] for r in rows[1:]] == [["same_robot", "job=1 robot=duckiebot", "3"],
                                        ["same_robot", "job=2 robot=duckiebot2", "2"],
                                        ["robots", "robot=duckiebot", "3"], ["robots", "robot=duckiebot2", "2"],
                                        ["robots", "robot=all", "5"], ["labs", "lab=loop", "5"]]
    mpd_mean = rows[0].index("mpd mean (m)")
    assert float(rows[5][mpd_mean]) == pytest.approx(0.04)


def test_a_map_as_the_robots_describe_it_is_read_as_gd1():
    described = {"name": "loop", "tile_size": 0.585, "rows": 2, "cols": 2,
                 "tiles": [["floor/E", "grass/N"], ["straight/E", "curve_left/N"]]}
    gd1 = metrics_service.as_gd1(described)
    assert gd1["tiles"] == [["floor", "grass"], ["straight/E", "curve_left/N"]]
    assert metrics_service.maps.parse_map(gd1, "loop").tile_size == 0.585


def test_a_pose_stored_twice_at_one_time_counts_once():
    m = metrics_service.maps.parse_map(LOOP, "loop")
    poses = drive(0.0)
    doubled = [p for p in poses for _ in (0, 1)]
    assert metrics_service.pose_log(doubled) == metrics_service.pose_log(poses)
    assert metrics_service.robot_metrics(m, doubled) == metrics_service.robot_metrics(m, poses)
