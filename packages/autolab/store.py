"""The package's tables (agents, jobs, their steps and episodes) and plain reads and writes of
them. Rules live in jobs.py; this module only stores."""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import text

from dashboard.api import Migration


def _create(conn) -> None:
    conn.execute(text(
        "CREATE TABLE autolab_agents (name TEXT PRIMARY KEY, kind TEXT NOT NULL, image TEXT, "
        "command TEXT, env TEXT NOT NULL DEFAULT '{}', created_at REAL NOT NULL, created_by TEXT NOT NULL)"))
    conn.execute(text(
        "CREATE TABLE autolab_jobs (id INTEGER PRIMARY KEY AUTOINCREMENT, experiment TEXT NOT NULL, "
        "agent TEXT NOT NULL, repetitions INTEGER NOT NULL, state TEXT NOT NULL, reason TEXT NOT NULL DEFAULT '', "
        "definition TEXT NOT NULL, agent_spec TEXT NOT NULL, created_by TEXT NOT NULL, created_at REAL NOT NULL, "
        "started_at REAL, finished_at REAL)"))
    conn.execute(text("CREATE INDEX autolab_jobs_state ON autolab_jobs (state, id)"))
    conn.execute(text(
        "CREATE TABLE autolab_steps (id INTEGER PRIMARY KEY AUTOINCREMENT, job_id INTEGER NOT NULL "
        "REFERENCES autolab_jobs(id), episode INTEGER, step TEXT NOT NULL, state TEXT NOT NULL, "
        "reason TEXT NOT NULL DEFAULT '', detail TEXT NOT NULL DEFAULT '{}', at REAL NOT NULL)"))
    conn.execute(text("CREATE INDEX autolab_steps_job ON autolab_steps (job_id, id)"))
    conn.execute(text(
        "CREATE TABLE autolab_episodes (job_id INTEGER NOT NULL REFERENCES autolab_jobs(id), idx INTEGER NOT NULL, "
        "state TEXT NOT NULL, termination TEXT, reason TEXT NOT NULL DEFAULT '', robots TEXT NOT NULL DEFAULT '{}', "
        "folder TEXT NOT NULL, started_at REAL NOT NULL, ended_at REAL, PRIMARY KEY (job_id, idx))"))


MIGRATIONS = [Migration(1, "agents, jobs, steps, episodes", _create)]

JOB_FIELDS = ("id", "experiment", "agent", "repetitions", "state", "reason", "created_by", "created_at",
              "started_at", "finished_at")


class Store:
    def __init__(self, db):
        self.db = db

    # -- agents ---------------------------------------------------------------------------------
    def add_agent(self, name: str, kind: str, image: str | None, command: list[str] | None,
                  env: dict[str, str], by: str, at: float) -> None:
        with self.db.transaction() as conn:
            conn.execute(text(
                "INSERT INTO autolab_agents (name, kind, image, command, env, created_at, created_by) "
                "VALUES (:n, :k, :i, :c, :e, :t, :b)"),
                {"n": name, "k": kind, "i": image, "c": json.dumps(command) if command else None,
                 "e": json.dumps(env), "t": at, "b": by})

    def remove_agent(self, name: str) -> bool:
        with self.db.transaction() as conn:
            return conn.execute(text("DELETE FROM autolab_agents WHERE name = :n"), {"n": name}).rowcount > 0

    def agents(self) -> list[dict[str, Any]]:
        with self.db.read() as conn:
            rows = conn.execute(text("SELECT name, kind, image, command, env, created_at, created_by "
                                     "FROM autolab_agents ORDER BY name")).mappings().all()
        return [{**r, "command": json.loads(r["command"]) if r["command"] else None, "env": json.loads(r["env"])}
                for r in rows]

    # -- jobs -----------------------------------------------------------------------------------
    def insert_job(self, experiment: str, agent: str, repetitions: int, definition: dict, agent_spec: dict,
                   by: str, at: float, state: str) -> int:
        with self.db.transaction() as conn:
            result = conn.execute(text(
                "INSERT INTO autolab_jobs (experiment, agent, repetitions, state, definition, agent_spec, "
                "created_by, created_at) VALUES (:e, :a, :r, :s, :d, :g, :b, :t)"),
                {"e": experiment, "a": agent, "r": repetitions, "s": state, "d": json.dumps(definition),
                 "g": json.dumps(agent_spec), "b": by, "t": at})
            return int(result.lastrowid)

    def set_job_state(self, job_id: int, state: str, reason: str, at: float, *, started: bool = False,
                      finished: bool = False, only_from: tuple[str, ...] = ()) -> bool:
        """Write the new state; with ``only_from``, only if the job is in one of those states
        (so that two writers cannot both move it)."""
        sets = "state = :s, reason = :r" + (", started_at = :t" if started else "") + \
            (", finished_at = :t" if finished else "")
        where = "id = :id" + (" AND state IN (" + ", ".join(f":f{i}" for i in range(len(only_from))) + ")"
                              if only_from else "")
        params = {"s": state, "r": reason, "t": at, "id": job_id, **{f"f{i}": s for i, s in enumerate(only_from)}}
        with self.db.transaction() as conn:
            return conn.execute(text(f"UPDATE autolab_jobs SET {sets} WHERE {where}"), params).rowcount > 0

    def job(self, job_id: int, full: bool = False) -> dict | None:
        cols = ", ".join(JOB_FIELDS) + (", definition, agent_spec" if full else "")
        with self.db.read() as conn:
            row = conn.execute(text(f"SELECT {cols} FROM autolab_jobs WHERE id = :id"), {"id": job_id}).mappings().first()
        if row is None:
            return None
        job = dict(row)
        if full:
            job["definition"], job["agent_spec"] = json.loads(job["definition"]), json.loads(job["agent_spec"])
        return job

    def jobs(self, states: tuple[str, ...] = (), limit: int = 100) -> list[dict]:
        where = ("WHERE state IN (" + ", ".join(f":s{i}" for i in range(len(states))) + ")") if states else ""
        params = {f"s{i}": s for i, s in enumerate(states)} | {"limit": limit}
        order = "id ASC" if states else "id DESC"
        with self.db.read() as conn:
            rows = conn.execute(text(f"SELECT {', '.join(JOB_FIELDS)} FROM autolab_jobs {where} "
                                     f"ORDER BY {order} LIMIT :limit"), params).mappings().all()
        return [dict(r) for r in rows]

    # -- steps ----------------------------------------------------------------------------------
    def add_step(self, job_id: int, step: str, state: str, reason: str, at: float, episode: int | None = None,
                 detail: dict | None = None) -> None:
        with self.db.transaction() as conn:
            conn.execute(text(
                "INSERT INTO autolab_steps (job_id, episode, step, state, reason, detail, at) "
                "VALUES (:j, :e, :s, :st, :r, :d, :t)"),
                {"j": job_id, "e": episode, "s": step, "st": state, "r": reason, "d": json.dumps(detail or {}), "t": at})

    def steps(self, job_id: int) -> list[dict]:
        with self.db.read() as conn:
            rows = conn.execute(text("SELECT episode, step, state, reason, detail, at FROM autolab_steps "
                                     "WHERE job_id = :j ORDER BY id"), {"j": job_id}).mappings().all()
        return [{**r, "detail": json.loads(r["detail"])} for r in rows]

    # -- episodes -------------------------------------------------------------------------------
    def add_episode(self, job_id: int, index: int, folder: str, robots: dict, at: float) -> None:
        with self.db.transaction() as conn:
            conn.execute(text(
                "INSERT INTO autolab_episodes (job_id, idx, state, robots, folder, started_at) "
                "VALUES (:j, :i, 'running', :r, :f, :t)"),
                {"j": job_id, "i": index, "r": json.dumps(robots), "f": folder, "t": at})

    def end_episode(self, job_id: int, index: int, state: str, termination: str | None, reason: str,
                    at: float) -> None:
        with self.db.transaction() as conn:
            conn.execute(text(
                "UPDATE autolab_episodes SET state = :s, termination = :term, reason = :r, ended_at = :t "
                "WHERE job_id = :j AND idx = :i"),
                {"s": state, "term": termination, "r": reason, "t": at, "j": job_id, "i": index})

    def episodes(self, job_id: int) -> list[dict]:
        with self.db.read() as conn:
            rows = conn.execute(text("SELECT idx, state, termination, reason, robots, folder, started_at, ended_at "
                                     "FROM autolab_episodes WHERE job_id = :j ORDER BY idx"), {"j": job_id}).mappings().all()
        return [{**r, "robots": json.loads(r["robots"])} for r in rows]

    def episode(self, job_id: int, index: int) -> dict | None:
        return next((e for e in self.episodes(job_id) if e["idx"] == index), None)
