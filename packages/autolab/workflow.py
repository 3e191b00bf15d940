"""The run of one job, step by step: compliance per robot -> environment -> per episode: init
(place) -> synchronised start -> run with termination detection -> validation. Each step is
written with its time and reason before the console acts on its outcome; whenever the console
is not sure, the robots are stopped."""

from __future__ import annotations

import json
import logging
import math
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from . import agents as agent_runner
from .agents import AgentSpec, AgentUnusable
from .definitions import Experiment, Role
from .jobs import ABORTED, ERROR, FAILED, HOST_ERROR, SUCCESS, TIMEOUT
from .lab import CAMERA, TELEMETRY, HostError, latest_value
from .metrics_service import MAP_FILE
from .recorder import Recorder, aido_commands, read_envelopes
from .recording import EpisodeRecording, finish_episode

log = logging.getLogger("dashboard.pkg.autolab")
TICK_S = 0.05
MOVED_M = 0.02
LIGHTS_WAIT_S = 5.0  # how long the environment check waits for a first light level


class JobEnds(Exception):
    """The job ends now with ``state`` (the agent's fault, a timeout, ...)."""

    def __init__(self, state: str, reason: str):
        super().__init__(reason)
        self.state, self.reason = state, reason


@dataclass
class EpisodeOutcome:
    state: str  # completed | invalidated | aborted
    termination: str | None
    reason: str = ""
    detail: dict = field(default_factory=dict)


class Workflow:
    """The steps of one job, on the runner's thread (runner.py), with the runner's lab, settings
    and the placements the operator confirms."""

    def __init__(self, runner):
        self.jobs, self.lab, self.lab_config, self.data_dir = runner.jobs, runner.lab, runner.lab_config, runner.data_dir
        self._runner = runner
        self.confirmations = runner.confirmations  # shared: the API sets the operator's confirmation there
        self.logs_before = runner.logs_before

    @property
    def settings(self):
        return self._runner.settings

    # -- one job --------------------------------------------------------------------------------
    def run(self, job: dict) -> None:
        job_id = job["id"]
        experiment = Experiment.model_validate(job["definition"])
        spec = AgentSpec.model_validate(job["agent_spec"])
        assignment: dict[str, object] = {}
        try:
            assignment = self.assign(experiment)
            self.jobs.step(job_id, "assign", "ok", ", ".join(f"{slot}: {link.name}" for slot, link in assignment.items()),
                           detail={slot: link.name for slot, link in assignment.items()})
            folder = self.data_dir / "jobs" / str(job_id)
            folder.mkdir(parents=True, exist_ok=True)
            lab_map = self.lab.map()
            if lab_map is not None:  # the metrics are computed on the map the job ran on
                (folder / MAP_FILE).write_text(json.dumps(lab_map.describe()))
            (folder / "robots.json").write_text(json.dumps(  # for the report: what each robot is
                {link.name: {k: v for k, v in link.description.items() if k != "map"} for link in assignment.values()},
                default=str))
            self.compliance(job_id, experiment, assignment, folder)
            self.environment(job_id, experiment, assignment, folder)
            outcomes = []
            for index in range(1, job["repetitions"] + 1):
                if self.jobs.abort_requested(job_id):
                    break
                outcomes.append(self.episode(job_id, index, experiment, spec, assignment, folder / f"episode-{index}"))
                if outcomes[-1].state == "aborted":
                    break
            if self.jobs.abort_requested(job_id):
                return  # the job already reads aborted
            invalid = [(i + 1, o) for i, o in enumerate(outcomes) if o.state == "invalidated"]
            if invalid:
                index, outcome = invalid[0]
                self.jobs.finish(job_id, HOST_ERROR, f"episode {index} invalidated: {outcome.reason}")
            else:
                self.jobs.step(job_id, "done", "ok", f"{len(outcomes)} episodes")
                self.jobs.finish(job_id, SUCCESS, "")
        except JobEnds as exc:
            self.jobs.finish(job_id, exc.state, exc.reason)
        except HostError as exc:
            self.jobs.step(job_id, "host", "failed", str(exc))
            self.jobs.finish(job_id, HOST_ERROR, str(exc))
        except AgentUnusable as exc:
            self.jobs.step(job_id, "agent", "failed", str(exc))
            self.jobs.finish(job_id, ERROR, str(exc))
        except Exception as exc:  # ours: the job must still end with a reason
            log.exception("job %s failed", job_id)
            self.jobs.finish(job_id, HOST_ERROR, f"internal error: {type(exc).__name__}: {exc}")
        finally:
            for link in assignment.values():
                self.lab.stop(link)

    def assign(self, experiment: Experiment) -> dict[str, object]:
        """The experiment's robots, in order, get the lab's robots in their configured order."""
        links = self.lab.links()
        if len(links) < len(experiment.robots):
            raise HostError(f"the experiment needs {len(experiment.robots)} robots; the lab has {len(links)}")
        assignment = {slot.id: link for slot, link in zip(experiment.robots, links)}
        offline = [link.name for link in assignment.values() if not link.online]
        if offline:
            raise HostError(f"robot {', '.join(offline)} offline")
        lab_map = self.lab.map()
        if lab_map is not None and lab_map.name != experiment.map:
            raise HostError(f"the lab's map is {lab_map.name!r}; the experiment needs {experiment.map!r}")
        for slot in experiment.robots:
            if slot.role is Role.active:
                self.lab_config.fifos_for(assignment[slot.id])  # raises HostError when it has no AIDO endpoint
        return assignment

    # -- checks ---------------------------------------------------------------------------------
    def compliance(self, job_id: int, experiment: Experiment, assignment: dict, folder: Path) -> None:
        env = experiment.environment
        reports, failures = {}, []
        deadline = time.monotonic() + self.settings.compliance_wait_s
        for slot, link in assignment.items():
            report = {"robot": link.name, "slot": slot}
            while time.monotonic() < deadline and (link.rate(CAMERA) or (0, 0))[0] < env.min_camera_fps:
                time.sleep(0.1)  # the rate needs a couple of seconds of frames to be measured
            fps = (link.rate(CAMERA) or (0.0, 0.0))[0]
            age = link.age(CAMERA)
            latency = link.latency_ms()
            telemetry = latest_value(link, TELEMETRY)
            battery = ((telemetry.payload if telemetry is not None and isinstance(telemetry.payload, dict) else {})
                       .get("battery") or {}).get("percentage")
            report.update(camera_fps=round(fps, 2), camera_age_s=None if age is None else round(age, 3),
                          latency_ms=latency, battery_percent=battery, actuation=self._actuation(link))
            problems = []
            if fps < env.min_camera_fps:
                problems.append(f"camera at {fps:.1f} fps (needs {env.min_camera_fps:g})")
            if age is None or age > env.max_camera_age_s:
                problems.append("no camera frame" if age is None else f"newest frame {age:.2f} s old")
            if latency is None or latency > env.max_link_latency_ms:
                problems.append("link latency unknown" if latency is None else f"link latency {latency:.0f} ms")
            if battery is not None and battery < env.min_battery_percent:
                problems.append(f"battery at {battery:.0f} %")
            if report["actuation"] != "ok":
                problems.append(f"actuation: {report['actuation']}")
            report["ok"], report["problems"] = not problems, problems
            reports[link.name] = report
            if problems:
                failures.append(f"{link.name}: {', '.join(problems)}")
        (folder / "compliance.json").write_text(json.dumps(reports, indent=1))
        if failures:
            self.jobs.step(job_id, "compliance", "failed", "; ".join(failures), detail=reports)
            raise HostError("compliance failed: " + "; ".join(failures))
        self.jobs.step(job_id, "compliance", "ok", f"{len(reports)} robots fit", detail=reports)

    def _actuation(self, link) -> str:
        """A short test command: the robot must apply it (not hold it) and acknowledge in time."""
        try:
            ack = link.wait_ack(link.drive(0.05, 0.0), timeout=0.5)
        except Exception as exc:
            return f"cannot command: {exc}"
        finally:
            self.lab.stop(link)
        if ack is None:
            return "no acknowledgement within 0.5 s"
        return "ok" if ack.held is None else f"held: {ack.held}"

    def environment(self, job_id: int, experiment: Experiment, assignment: dict, folder: Path) -> None:
        s = self.settings
        deadline = time.monotonic() + LIGHTS_WAIT_S
        while True:  # a robot just linked reports its lights with its first telemetry
            levels = {link.name: self.lab.lights(link) for link in assignment.values()}
            known = [v for v in levels.values() if v is not None]
            if known or time.monotonic() >= deadline:
                break
            time.sleep(TICK_S)
        level = known[0] if known else None
        verdict = "unknown" if level is None else "ok" if s.lights_ok_min <= level <= s.lights_ok_max else \
            "too_dark" if level < s.lights_ok_min else "too_bright"
        report = {"illumination": verdict, "lights": levels, "required": experiment.environment.illumination}
        (folder / "environment.json").write_text(json.dumps(report, indent=1))
        if experiment.environment.illumination == "ok" and verdict != "ok":
            self.jobs.step(job_id, "environment", "failed", f"illumination {verdict}", detail=report)
            raise HostError(f"environment not ready: illumination {verdict}")
        self.jobs.step(job_id, "environment", "ok", f"illumination {verdict}", detail=report)

    # -- one episode ----------------------------------------------------------------------------
    def episode(self, job_id: int, index: int, experiment: Experiment, spec: AgentSpec, assignment: dict,
                folder: Path) -> EpisodeOutcome:
        folder.mkdir(parents=True, exist_ok=True)
        names = {slot: link.name for slot, link in assignment.items()}
        self.jobs.store.add_episode(job_id, index, str(folder), names, time.time())
        self.initialise(job_id, index, experiment, assignment)
        active = [s for s in experiment.robots if s.role is Role.active]
        started: dict[str, agent_runner.Running] = {}
        outcome = EpisodeOutcome("aborted", None, "aborted")
        lights_at_start = {link.name: self.lab.lights(link) for link in assignment.values()}
        # opening the recording takes a moment (rerun's file sink): before the episode's clock
        # starts, so that the poses from t0 on are all recorded (a late start read as a gap)
        recording = EpisodeRecording(folder, list(assignment.values()), time.time(), job_id, index)
        t0 = recording.t0 = time.time()
        recorder = Recorder(self.lab, list(names.values()), t0)
        try:
            with recorder, recording:
                def launch(name: str) -> agent_runner.Running:
                    link = assignment_by_name(assignment, name)
                    return agent_runner.start(spec, self.lab_config.fifos_for(link), name, folder / f"agent-{name}",
                                              self.settings, f"job-{job_id}")

                for slot in active:  # the endpoint logs each session in a new file: those before are not this episode's
                    link = assignment[slot.id]
                    self.logs_before[link.name] = set(_session_logs(self.lab_config.fifos_for(link), link.name))
                for slot in active:  # the synchronised start: every agent in one go, passive robots parked
                    name = assignment[slot.id].name
                    started[name] = launch(name)
                self.jobs.step(job_id, "start", "ok", f"agent {spec.name} started on "
                               f"{', '.join(started)}", episode=index)
                outcome = self.watch(job_id, index, experiment, assignment, started, recorder, t0, lights_at_start)
                ended_at = time.time() - t0
        except (JobEnds, HostError, AgentUnusable) as exc:
            state = exc.state if isinstance(exc, JobEnds) else HOST_ERROR if isinstance(exc, HostError) else ERROR
            self.jobs.store.end_episode(job_id, index, state, None, str(exc), time.time())
            self.jobs.step(job_id, "run", "failed", str(exc), episode=index)
            raise
        finally:
            for name, running in started.items():
                running.stop()
            for link in assignment.values():
                self.lab.stop(link)
            self._keep(folder, started, assignment, t0, recorder, experiment)
            finish_episode(recording, folder, self.lab.map(),
                           {link.name: [(0.0, lights_at_start.get(link.name)), (time.time() - t0, self.lab.lights(link))]
                            for link in assignment.values() if lights_at_start.get(link.name) is not None})
        self.jobs.step(job_id, "run", "ok", f"ended: {outcome.termination or outcome.state} after {ended_at:.1f} s",
                       episode=index, detail=outcome.detail)
        if outcome.state == "completed":
            problems = recorder.problems(ended_at)
            if problems:
                outcome = EpisodeOutcome("invalidated", outcome.termination, "; ".join(problems))
        self.jobs.step(job_id, "validate", "ok" if outcome.state == "completed" else "failed",
                       outcome.reason or "data complete, poses without gaps, lighting stable", episode=index)
        self.jobs.store.end_episode(job_id, index, outcome.state, outcome.termination, outcome.reason, time.time())
        return outcome

    def initialise(self, job_id: int, index: int, experiment: Experiment, assignment: dict) -> None:
        placements = {assignment[s.id].name: (s.pose.x, s.pose.y, s.pose.yaw) for s in experiment.robots}
        if all(link.description.get("backend") == "sim" for link in assignment.values()):
            self.lab.place(placements)
            time.sleep(0.3)  # a pose or two from the new place
            for name, (x, y, _) in placements.items():
                pose = self.lab.pose(name)
                if pose is None or math.hypot(pose.x - x, pose.y - y) > self.settings.placement_tolerance_m:
                    raise HostError(f"robot {name} is not at its initial pose")
            self.jobs.step(job_id, "init", "ok", "robots placed", episode=index, detail={"poses": placements})
            return
        confirmed = self.confirmations.setdefault(job_id, threading.Event())
        confirmed.clear()
        self.jobs.step(job_id, "init", "waiting", "place the robots at their initial poses and confirm",
                       episode=index, detail={"poses": placements})
        deadline = time.monotonic() + self.settings.confirm_timeout_s
        while not confirmed.wait(0.2):
            if self.jobs.abort_requested(job_id):
                raise JobEnds(ABORTED, "aborted")
            if time.monotonic() > deadline:
                raise HostError("nobody confirmed the robots' placement")
        self.jobs.step(job_id, "init", "ok", "placement confirmed by the operator", episode=index)

    def watch(self, job_id: int, index: int, experiment: Experiment, assignment: dict, started: dict,
              recorder: Recorder, t0: float, lights_at_start: dict) -> EpisodeOutcome:
        spoken: set[str] = set()
        outcome = self._watch(job_id, index, experiment, assignment, started, recorder, t0, lights_at_start, spoken)
        silent = sorted(set(started) - spoken)
        if silent and outcome.state == "completed":  # an agent that never answered did not take part
            raise JobEnds(TIMEOUT, f"the agent on {', '.join(silent)} sent no commands in {time.time() - t0:.0f} s")
        return outcome

    def _watch(self, job_id: int, index: int, experiment: Experiment, assignment: dict, started: dict,
               recorder: Recorder, t0: float, lights_at_start: dict, spoken: set[str]) -> EpisodeOutcome:
        s = self.settings
        lab_map = self.lab.map()
        active = [assignment[slot.id] for slot in experiment.robots if slot.role is Role.active]
        links = list(assignment.values())
        history: dict[str, list] = {link.name: [] for link in active}
        term = experiment.termination
        while True:
            time.sleep(TICK_S)
            now = time.time()
            t = now - t0
            if self.jobs.abort_requested(job_id):
                return EpisodeOutcome("aborted", "aborted", "aborted by the operator")
            for name, running in list(started.items()):
                code = running.exit_code()
                if code is not None:
                    tail = running.log_text()[-1500:]
                    raise JobEnds(FAILED, f"the agent on {name} exited with code {code} after {t:.1f} s"
                                  + (f"; its last output: {tail}" if tail else ""))
                if name not in spoken and self._agent_spoke(self.lab_config.fifos_for(assignment_by_name(assignment, name)),
                                                            name, t0):
                    spoken.add(name)
                if name not in spoken and t > s.first_commands_timeout_s:
                    raise JobEnds(TIMEOUT, f"the agent on {name} sent no commands in {s.first_commands_timeout_s:g} s")
            for link in links:
                if not link.online:
                    raise HostError(f"robot {link.name} went offline during the episode")
                level, before = self.lab.lights(link), lights_at_start.get(link.name)
                if level is not None and before is not None and abs(level - before) > s.lights_tolerance:
                    return EpisodeOutcome("invalidated", "lighting_changed",
                                          f"lighting changed during the run ({before:g} -> {level:g})")
            if t >= experiment.time_limit_s:
                return EpisodeOutcome("completed", "time_limit")
            if term.collision:
                hit = self._collision(recorder, links)
                if hit:
                    return EpisodeOutcome("completed", "collision", hit)
            for link in active:
                pose = self.lab.pose(link.name)
                if pose is None or pose.t < t0:
                    continue
                if term.left_drivable_area and lab_map is not None and not lab_map.drivable_at(pose.x, pose.y):
                    return EpisodeOutcome("completed", "left_drivable_area",
                                          f"{link.name} left the road at ({pose.x:.2f}, {pose.y:.2f})")
                trail = history[link.name]
                trail.append(pose)
                if term.not_moving_s and t > term.not_moving_s:
                    window = [p for p in trail if p.t >= pose.t - term.not_moving_s]
                    del trail[:len(trail) - len(window)]
                    if window and window[0].t <= pose.t - term.not_moving_s + 0.5 and \
                            max(math.hypot(p.x - pose.x, p.y - pose.y) for p in window) < MOVED_M:
                        return EpisodeOutcome("completed", "not_moving",
                                              f"{link.name} did not move for {term.not_moving_s:g} s")

    def _collision(self, recorder: Recorder, links: list) -> str | None:
        reported = recorder.collisions()
        if reported:
            e = reported[0]
            return f"{e['robot']} collided with {e['data'].get('other')}"
        poses = [(link.name, self.lab.pose(link.name)) for link in links]
        poses = [(n, p) for n, p in poses if p is not None]
        for i, (a, pa) in enumerate(poses):
            for b, pb in poses[i + 1:]:
                if math.hypot(pa.x - pb.x, pa.y - pb.y) < self.settings.collision_distance_m:
                    return f"{a} and {b} are {math.hypot(pa.x - pb.x, pa.y - pb.y):.2f} m apart (they touch)"
        return None

    def _agent_spoke(self, fifos: Path, robot: str, t0: float) -> bool:
        log_file = _episode_log(fifos, robot, t0, self.logs_before.get(robot, set()))
        return log_file is not None and any(e.get("topic") == "commands" for e in read_envelopes(log_file))

    def _keep(self, folder: Path, started: dict, assignment: dict, t0: float, recorder: Recorder,
              experiment: Experiment) -> None:
        """Everything the episode produced, in its folder: AIDO logs, agent output, data."""
        commands = []
        for name, running in started.items():
            (folder / f"agent-{name}.log").write_text(running.log_text())
            try:
                fifos = self.lab_config.fifos_for(assignment_by_name(assignment, name))
            except HostError:
                continue
            log_file = _episode_log(fifos, name, t0, self.logs_before.get(name, set()))
            if log_file is not None:
                shutil.copyfile(log_file, folder / f"aido-{name}.cbor")
                commands += [{"robot": name, **c} for c in aido_commands(folder / f"aido-{name}.cbor", t0)]
        recorder.write(folder, experiment.map, commands)


def assignment_by_name(assignment: dict, name: str):
    return next(link for link in assignment.values() if link.name == name)


def _session_logs(fifos: Path, robot: str) -> list[Path]:
    return list((fifos / "logs").glob(f"{robot}-s*-e*.cbor"))


def _episode_log(fifos: Path, robot: str, t0: float, before: set[Path]) -> Path | None:
    """The AIDO endpoint's log of the episode that began after ``t0`` on ``robot``: a file that
    was not there when its agent started (the previous agent's session may still be writing its
    own, its last words, after ``t0``)."""
    logs = [p for p in _session_logs(fifos, robot) if p not in before and p.stat().st_mtime >= t0 - 0.5]
    return max(logs, key=lambda p: p.stat().st_mtime) if logs else None
