"""The job rules (a plain service over real SQLite, with a clock of the test's own)."""

from __future__ import annotations

import sys

import pytest
from helpers import ROOT

from dashboard.storage import Database, migrate

sys.path.insert(0, str(ROOT / "packages"))
from autolab import definitions, jobs  # noqa: E402
from autolab.agents import make_spec  # noqa: E402
from autolab.store import MIGRATIONS, Store  # noqa: E402


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        self.t += 1
        return self.t


@pytest.fixture
def service(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'lab.db'}")
    migrate(db, "autolab", MIGRATIONS)
    experiments = definitions.load_all([definitions.BUNDLED_DIR])
    agents = {"fwd": make_spec(name="fwd", kind="command", command=["agent"])}
    yield jobs.Jobs(Store(db), lambda: experiments, lambda: agents, clock=Clock())
    db.dispose()


def test_unknown_names_and_bad_counts_create_nothing(service):
    for args, code in ((("nope", "fwd", 1), "unknown_experiment"), (("lf-loop", "nobody", 1), "unknown_agent"),
                       (("lf-loop", "fwd", 0), "invalid_repetitions"), (("lf-loop", "fwd", 101), "invalid_repetitions")):
        with pytest.raises(jobs.JobError) as err:
            service.submit(*args, by="op")
        assert err.value.code == code
    assert service.list() == []


def test_one_job_at_a_time_in_order(service):
    first = service.submit("lf-loop", "fwd", 3, by="op")
    second = service.submit("lf-passive", "fwd", 1, by="op")
    assert first["state"] == second["state"] == jobs.QUEUED
    taken = service.next_job()
    assert taken["id"] == first["id"] and taken["state"] == jobs.EVALUATING
    assert taken["definition"]["id"] == "lf-loop" and taken["agent_spec"]["command"] == ["agent"]
    assert service.next_job() is None  # the lab is busy
    assert service.finish(first["id"], jobs.SUCCESS)
    assert service.next_job()["id"] == second["id"]


def test_abort_is_written_first_and_wins(service):
    job = service.submit("lf-loop", "fwd", 1, by="op")
    service.next_job()
    assert service.abort(job["id"], by="admin")["state"] == jobs.ABORTED
    assert service.abort_requested(job["id"])
    assert not service.finish(job["id"], jobs.SUCCESS)  # the runner's late verdict does not overwrite it
    view = service.view(job["id"])
    assert view["state"] == jobs.ABORTED and view["reason"] == "aborted by admin"
    assert view["finished_at"] > view["started_at"]
    with pytest.raises(jobs.JobError) as err:
        service.abort(job["id"], by="admin")
    assert err.value.status == 409


def test_after_a_restart_an_evaluating_job_is_a_host_error_with_its_episodes(service):
    job = service.submit("lf-loop", "fwd", 3, by="op")
    service.next_job()
    service.store.add_episode(job["id"], 1, "/data/1", {"ego": "db"}, 1.0)
    service.store.end_episode(job["id"], 1, "completed", "time_limit", "", 2.0)
    service.store.add_episode(job["id"], 2, "/data/2", {"ego": "db"}, 3.0)
    queued = service.submit("lf-loop", "fwd", 1, by="op")
    assert service.recover() == [job["id"]]
    view = service.view(job["id"])
    assert view["state"] == jobs.HOST_ERROR and view["reason"] == jobs.INTERRUPTED
    assert [(e["index"], e["state"]) for e in view["episodes"]] == [(1, "completed"), (2, jobs.HOST_ERROR)]
    assert view["episodes"][0]["termination"] == "time_limit"
    assert service.view(queued["id"])["state"] == jobs.QUEUED  # waiting jobs still wait
    assert service.recover() == []


def test_steps_are_kept_in_order_with_their_times(service):
    job = service.submit("lf-loop", "fwd", 1, by="op")
    service.step(job["id"], "compliance", "ok", "3 robots fit", detail={"db": {"ok": True}})
    service.step(job["id"], "init", "ok", "placed", episode=1)
    steps = service.view(job["id"])["steps"]
    assert [(s["step"], s["episode"]) for s in steps] == [("queued", None), ("compliance", None), ("init", 1)]
    assert [s["at"] for s in steps] == sorted(s["at"] for s in steps)
    assert steps[1]["detail"] == {"db": {"ok": True}}


def test_a_job_the_runner_cannot_run_ends_as_a_host_error_and_the_queue_goes_on(service, tmp_path):
    """A fault of ours (here a stored definition that no longer validates) must not leave the
    job evaluating, which would hold up every job after it."""
    import contextlib

    from autolab.runner import Runner

    from sqlalchemy import text

    broken = service.submit("lf-loop", "fwd", 1, by="op")
    with service.store.db.transaction() as conn:  # the stored copy of its definition, spoiled
        conn.execute(text("UPDATE autolab_jobs SET definition = '{}' WHERE id = :id"), {"id": broken["id"]})
    after = service.submit("lf-passive", "fwd", 1, by="op")
    runner = Runner(contextlib.nullcontext(), service, lab=None, settings=lambda: None, lab_config=None,
                    data_dir=tmp_path)
    runner.run(service.next_job())
    ended = service.store.job(broken["id"])
    assert ended["state"] == jobs.HOST_ERROR and ended["reason"].startswith("internal error: ValidationError")
    assert service.next_job()["id"] == after["id"]
