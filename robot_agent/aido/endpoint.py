"""The robot side of the AIDO lane-following agent protocol (``protocol_agent_DB20_timestamps``).

Like the reference experiment manager: the robot side creates ``<dir>/<robot>-in`` and writes to
it; the agent reads it (``AIDONODE_DATA_IN``) and writes ``<dir>/<robot>-out``
(``AIDONODE_DATA_OUT=fifo:...``). Per episode: seed, episode_start, then every 50 ms
observations (camera JPEG and odometry, with timestamps) and get_commands -> commands, which
are applied to the robot through the agent's safety rules. A dead, aborting or misbehaving
agent stops the robot and ends the episode; the endpoint then waits for the next agent. Each
session has pipes of its own: once an agent has attached, ``-in`` is replaced by a fresh FIFO
and ``-out`` removed, so nothing of one session can reach the next agent. Every envelope
exchanged is appended to a per-episode log of concatenated CBOR envelopes.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import select
import stat
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cbor2

from ..backends.base import CAMERA_STREAM
from ..backends.db21 import velocity_for_pwm
from .wire import DeadPeer, WireError, control, read_item, topic, write_item

if TYPE_CHECKING:
    from ..agent import Agent

log = logging.getLogger("robot_agent.aido")
CLIENT = "aido"
LED_NAMES = ("center", "front_left", "front_right", "back_left", "back_right")


class EpisodeEnded(Exception):
    """The episode stops early (the agent aborted, left, or broke the protocol)."""


class AidoEndpoint:
    def __init__(self, agent: "Agent", folder: Path, robot: str, steps: int = 0, dt: float = 0.05,
                 episodes: int = 1, first_timeout: float = 60.0, step_timeout: float = 5.0, seed: int = 0):
        self.agent, self.folder, self.robot = agent, Path(folder), robot
        self.steps, self.dt, self.episodes = steps, dt, episodes  # steps 0: until the agent leaves
        self.first_timeout, self.step_timeout, self.seed = first_timeout, step_timeout, seed
        self.path_in = self.folder / f"{robot}-in"
        self.path_out = self.folder / f"{robot}-out"
        self.log_dir = self.folder / "logs"
        self._stop = threading.Event()
        self._log = None  # the open episode log, while an episode runs
        self.results: list[dict] = []  # one per episode: name, steps, ended (why), log

    async def run(self) -> None:
        try:
            await asyncio.to_thread(self.serve_forever)
        except asyncio.CancelledError:
            self._stop.set()
            raise

    # -- sessions -------------------------------------------------------------------------------
    def serve_forever(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self.log_dir.mkdir(exist_ok=True)
        _make_fifo(self.path_in)
        session = 0
        while not self._stop.is_set():
            session += 1
            try:
                self._serve_one(session)
            except Exception:
                log.exception("AIDO session %d failed", session)
            finally:
                self._stop_robot()

    def _serve_one(self, session: int) -> None:
        log.info("AIDO: waiting for an agent on %s", self.path_in)
        pipes = self._connect()
        if pipes is None:
            return
        out_fh, in_fd = pipes
        log.info("AIDO: agent attached (session %d)", session)
        try:
            self._exchange_capabilities(out_fh, in_fd)
            self._send(out_fh, in_fd, topic("seed", self.seed), None, expect=())
            for n in range(1, self.episodes + 1):
                if self._stop.is_set():
                    break
                self._episode(out_fh, in_fd, f"{self.robot}-s{session}-e{n}")
        except (DeadPeer, WireError, EpisodeEnded) as exc:
            log.warning("AIDO session %d ended: %s", session, exc)
        finally:
            out_fh.close()  # the agent sees the end of its input and leaves
            # its last words are read (a write into a closed pipe would fail its exit); a next
            # agent meanwhile waits on its fresh pipes (_retire_names), never on these
            _drain_until_closed(in_fd, timeout=5.0)
            os.close(in_fd)

    def _connect(self):
        """Wait for an agent: it opens our ``-in`` for reading and its ``-out`` for writing, in
        either order, so both ends are opened side by side (a blocking open of a FIFO returns
        when the other side arrives)."""
        writer = None
        reader_box: list[int] = []
        opener: threading.Thread | None = None
        attached_at = None
        while not self._stop.is_set():
            if writer is None:
                try:
                    fd = os.open(self.path_in, os.O_WRONLY | os.O_NONBLOCK)
                    os.set_blocking(fd, True)
                    writer = os.fdopen(fd, "wb", buffering=0)
                except OSError:  # ENXIO: nobody reads yet
                    pass
            if opener is None and self.path_out.exists() and stat.S_ISFIFO(self.path_out.stat().st_mode):
                opener = threading.Thread(target=lambda: reader_box.append(os.open(self.path_out, os.O_RDONLY)),
                                          daemon=True)
                opener.start()
            if writer is not None and reader_box:
                self._retire_names()
                return writer, reader_box[0]
            if (writer is not None or opener is not None) and attached_at is None:
                attached_at = time.monotonic()
            if attached_at is not None and time.monotonic() - attached_at > self.first_timeout:
                log.warning("AIDO: the agent attached only one of its pipes; giving up on it")
                break
            self._stop.wait(0.05)
        if writer is not None:
            writer.close()
        if opener is not None and not reader_box:
            _release_blocked_open(self.path_out)
            opener.join(timeout=1)
        for fd in reader_box:
            os.close(fd)
        return None

    def _retire_names(self) -> None:
        """This session holds both ends of its pipes: from now on the names lead elsewhere, a
        fresh ``-in`` and no ``-out`` (the next agent makes its own), so an agent that comes
        while this session runs or after it ends, however its agent ends, never opens this
        session's pipes and never reads what was written for another agent."""
        _fresh_fifo(self.path_in)
        self.path_out.unlink(missing_ok=True)

    def _exchange_capabilities(self, out_fh, in_fd) -> None:
        write_item(out_fh, control("capabilities", {"z2": {"protocol-reflection": True}}))
        seen = False
        while True:  # understood, capabilities, over
            reply = read_item(in_fd, self.first_timeout)
            code = reply.get("control") if isinstance(reply, dict) else None
            if code == "capabilities":
                seen = True
            elif code == "over":
                break
            elif code in ("aborted", "not-understood"):
                raise WireError(f"the agent refused the handshake: {str(reply.get('data'))[:500]}")
        if not seen:
            raise WireError("the agent did not state its capabilities")

    def _episode(self, out_fh, in_fd, name: str) -> None:
        path = self.log_dir / f"{name}.cbor"
        result = {"name": name, "steps": 0, "ended": "completed", "log": str(path)}
        self.results.append(result)
        with path.open("wb") as episode_log:
            self._log = episode_log
            try:
                self._send(out_fh, in_fd, topic("episode_start", {"episode_name": name, "yaml_payload": "{}"}), None)
                t0 = time.monotonic()
                step = 0
                while not self._stop.is_set() and (self.steps == 0 or step < self.steps):
                    t = time.monotonic() - t0
                    self._send(out_fh, in_fd, topic("observations", self._observations()), None)
                    answers = self._send(out_fh, in_fd, topic("get_commands", {"at_time": t}), "commands")
                    self._apply(answers["commands"])
                    step += 1
                    result["steps"] = step
                    time.sleep(max(0.0, t0 + step * self.dt - time.monotonic()))
            except (EpisodeEnded, DeadPeer, WireError) as exc:
                result["ended"] = str(exc)
                raise
            finally:
                self._stop_robot()
                self._log = None
        log.info("AIDO episode %s: %d steps, %s", name, result["steps"], result["ended"])

    # -- one exchange ---------------------------------------------------------------------------
    def _send(self, out_fh, in_fd, msg: dict, want: str | None, expect=("commands",)) -> dict:
        """Send one topic message; read understood, topic messages, over. Returns {topic: data}."""
        self._record(msg)
        write_item(out_fh, msg)
        # starting an episode may take an agent a little longer than one step
        timeout = self.step_timeout * (4 if msg["topic"] in ("seed", "episode_start") else 1)
        answers: dict[str, Any] = {}
        while True:
            item = read_item(in_fd, timeout)
            if not isinstance(item, dict):
                raise EpisodeEnded(f"protocol violation: not a map: {_short(item)}")
            if "control" in item:
                code = item["control"]
                if code == "understood":
                    continue
                if code == "over":
                    break
                if code == "aborted":
                    raise EpisodeEnded(f"the agent aborted: {str(item.get('data', ''))[:2000]}")
                if code == "not-understood":
                    raise EpisodeEnded(f"the agent did not understand {msg['topic']}: {str(item.get('data', ''))[:500]}")
                continue  # other control codes carry nothing for us
            compat = item.get("compat")
            if not isinstance(compat, list) or "z2" not in compat or not isinstance(item.get("topic"), str):
                continue  # not a z2 topic message: dropped, as the reference does
            self._record(item)
            if item["topic"] not in expect:
                raise EpisodeEnded(f"protocol violation: unexpected topic {item['topic']!r}")
            answers[item["topic"]] = item.get("data")
        if want and want not in answers:
            raise EpisodeEnded(f"protocol violation: no {want} in answer to {msg['topic']}")
        return answers

    def _record(self, envelope: dict) -> None:
        if self._log is not None:
            self._log.write(cbor2.dumps(envelope))
            self._log.flush()

    # -- the robot ------------------------------------------------------------------------------
    def _observations(self) -> dict:
        frame = self.agent.hub.latest(CAMERA_STREAM)
        odometry = self.agent.backend.odometry() or {"resolution_rad": 0.0, "axis_left_rad": 0.0, "axis_right_rad": 0.0}
        now = time.time()
        return {
            "camera": {"jpg_data": frame.payload if frame else b"", "timestamp": frame.stamp if frame else now},
            "odometry": {"resolution_rad": float(odometry["resolution_rad"]),
                         "axis_left_rad": float(odometry["axis_left_rad"]),
                         "axis_right_rad": float(odometry["axis_right_rad"]), "timestamp": now},
        }

    def _apply(self, commands: Any) -> None:
        try:
            wheels = commands["wheels"]
            left, right = float(wheels["motor_left"]), float(wheels["motor_right"])
        except (TypeError, KeyError, ValueError) as exc:
            raise EpisodeEnded(f"protocol violation: bad commands: {type(exc).__name__}") from None
        if not (math.isfinite(left) and math.isfinite(right)):
            raise EpisodeEnded("protocol violation: wheel commands must be finite")
        left, right = max(-1.0, min(1.0, left)), max(-1.0, min(1.0, right))
        decision = self.agent.drive(CLIENT, *velocity_for_pwm(left, right))
        if decision.held:
            log.debug("AIDO command held: %s", decision.held)
        leds = commands.get("LEDS") if isinstance(commands, dict) else None
        if isinstance(leds, dict):
            self.agent.backend.set_leds({k: leds[k] for k in LED_NAMES if isinstance(leds.get(k), dict)})

    def _stop_robot(self) -> None:
        self.agent.safety.client_lost(CLIENT)
        self.agent.backend.apply_velocity(0.0, 0.0)


def _short(item) -> str:
    return repr(item)[:200]


def _make_fifo(path: Path) -> None:
    if path.exists() and not stat.S_ISFIFO(path.stat().st_mode):
        raise RuntimeError(f"{path} exists and is not a FIFO")
    if not path.exists():
        os.mkfifo(path, 0o600)


def _fresh_fifo(path: Path) -> None:
    """A new FIFO under ``path``, in one step (the name never goes missing): whoever has the old
    one open keeps it, whoever opens the name from now on gets the new one."""
    spare = path.with_name(f".{path.name}.{os.getpid()}.new")
    spare.unlink(missing_ok=True)
    os.mkfifo(spare, 0o600)
    os.replace(spare, path)


def _drain_until_closed(fd: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
        if not ready or not os.read(fd, 65536):
            return


def _release_blocked_open(path: Path) -> None:
    """Complete a reader's blocking open() by opening the FIFO for writing for a moment."""
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:
        pass


def read_log(path: Path) -> list[dict]:
    """Every envelope of an episode log, in order."""
    items = []
    with Path(path).open("rb") as fh:
        decoder = cbor2.CBORDecoder(fh)
        while fh.peek(1):
            items.append(decoder.decode())
    return items
