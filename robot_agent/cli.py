"""``robot-agent``: run one robot (simulated or ROS 2) and serve the robot link."""

from __future__ import annotations

import argparse
import asyncio
import logging
import ssl
import sys
from pathlib import Path

from .backends.base import CAMERA_STREAM
from .safety import Limits
from robot_link.tls import certificate_fingerprint
from robot_link.tokens import read_or_create


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="robot-agent", description=__doc__)
    p.add_argument("--backend", choices=["sim", "ros"], default="sim")
    p.add_argument("--robot", default="duckiebot", help="robot (vehicle) name; the ROS namespace")
    p.add_argument("--listen", action="append", default=[], metavar="unix:PATH|tcp:HOST:PORT",
                   help="robot link address (repeatable); default unix:./robot-agent.sock")
    p.add_argument("--token-file", type=Path, default=None,
                   help="link token (created with a random token if missing); default next to the socket")
    p.add_argument("--tls-cert", type=Path, help="certificate for TCP listeners (with --tls-key)")
    p.add_argument("--tls-key", type=Path)
    p.add_argument("--map", default="loop", help="sim: a bundled map name (loop, intersections) or a YAML file")
    p.add_argument("--seed", type=int, default=0, help="sim: random seed (noise)")
    p.add_argument("--fps", type=float, default=30, help="sim: camera frames per second")
    p.add_argument("--jpeg-quality", type=int, default=80, help="sim: camera JPEG quality (1-100)")
    p.add_argument("--lab", type=int, metavar="N", help="sim: a lab of N robots in one world: ROBOT, ROBOT2, ..., ROBOTN")
    p.add_argument("--robots", metavar="A,B,...", help="sim: a lab of these robots in one world")
    p.add_argument("--pose-hz", type=float, default=20, help="sim: localization poses per second (10-100)")
    p.add_argument("--pose-noise", type=float, default=0.005, help="sim: localization noise, std of x and y (m)")
    p.add_argument("--pose-noise-yaw", type=float, default=0.01, help="sim: localization noise, std of yaw (rad)")
    p.add_argument("--deadman", type=float, default=0.5, help="seconds without a command before stopping (max 1)")
    p.add_argument("--max-speed", type=float, default=0.7, help="m/s")
    p.add_argument("--max-turn", type=float, default=8.0, help="rad/s")
    p.add_argument("--ros-profile", default="duckietown", choices=["duckietown", "generic"],
                   help="ros: the robot's topics and types (docs/robot-agent.md has the table)")
    p.add_argument("--ros-topic", action="append", default=[], metavar="ROLE=TOPIC",
                   help="ros: override one topic of the profile (repeatable; TOPIC relative to the "
                        "robot's namespace, or off)")
    p.add_argument("--ros-camera-topic", help="ros: short for --ros-topic camera=TOPIC")
    p.add_argument("--ros-cmd-topic", help="ros: short for --ros-topic drive=TOPIC")
    p.add_argument("--ros-cmd-type", default=None,
                   choices=["twist2d_stamped", "wheels_cmd_stamped", "twist_stamped", "twist"],
                   help="ros: the drive topic's type (default: the profile's)")
    p.add_argument("--aido-fifos", type=Path, help="serve the AIDO agent protocol through FIFOs in this folder")
    p.add_argument("--aido-steps", type=int, default=0, help="AIDO: steps per episode (0: until the agent leaves)")
    p.add_argument("--aido-episodes", type=int, default=1, help="AIDO: episodes per attached agent")
    p.add_argument("--aido-timeout", type=float, default=5.0, help="AIDO: seconds to wait for each answer")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p


def make_sim_backends(args, names: list[str]) -> list:
    """One SimBackend per robot, all views on one SimLab."""
    from .backends.sim.backend import SimBackend
    from .backends.sim.lab import SimLab
    from .backends.sim.world import load_map

    if not 1 <= args.jpeg_quality <= 100:
        raise ValueError("--jpeg-quality must be between 1 and 100")
    lab = SimLab(load_map(args.map), names, seed=args.seed, pose_noise_xy=args.pose_noise,
                 pose_noise_yaw=args.pose_noise_yaw)
    backends = [SimBackend(name, lab=lab, seed=args.seed, fps=args.fps, pose_hz=args.pose_hz) for name in names]
    for backend in backends:
        backend.camera.quality = args.jpeg_quality
    return backends


def make_backend(args):
    if args.backend == "sim":
        return make_sim_backends(args, [args.robot])[0]
    from .backends.ros import RosBackend
    from .backends.ros_profiles import resolve

    shorthands = (("camera", args.ros_camera_topic), ("drive", args.ros_cmd_topic))
    overrides = [f"{role}={topic}" for role, topic in shorthands if topic] + args.ros_topic
    return RosBackend(args.robot, resolve(args.ros_profile, overrides, args.ros_cmd_type))


def make_agent(backend, token: str, limits: Limits):
    """An Agent for the backend, with the backend's events (collisions, lights, LEDs) on its link."""
    from .agent import Agent
    from .safety import Safety

    agent = Agent(backend, token, Safety(limits))
    backend.set_event_sink(agent.publish_event)
    return agent


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.lab is not None or args.robots is not None:
        return main_lab(args)
    listen = args.listen or ([] if args.aido_fifos else ["unix:robot-agent.sock"])
    try:
        limits = Limits(max_v=args.max_speed, max_omega=args.max_turn, deadman_s=args.deadman)
        token_file = args.token_file or default_token_file(listen, "robot-agent.sock")
        token = read_or_create(token_file)
        tls = tls_context(args)
        backend = make_backend(args)
    except (ValueError, OSError) as exc:
        print(f"robot-agent: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"robot-agent: the {args.backend} backend is not available: {exc}. "
              "For ROS 2: pip install 'robot-dashboard[ros]' (or rclpy from apt).", file=sys.stderr)
        return 2

    agent = make_agent(backend, token, limits)
    extra = []
    if args.aido_fifos:
        from .aido.endpoint import AidoEndpoint

        extra.append(AidoEndpoint(agent, args.aido_fifos, args.robot, steps=args.aido_steps,
                                  episodes=args.aido_episodes, step_timeout=args.aido_timeout,
                                  seed=args.seed).run())
        agent.hub.hold(CAMERA_STREAM, "aido")  # an agent's first observation needs a fresh frame
    print(f"robot-agent: link token in {token_file}", flush=True)
    asyncio.run(agent.run_forever(listen, tls, extra))
    return 0


def default_token_file(listen: list[str], fallback_socket: str) -> Path:
    """Next to the first Unix socket the agent listens on."""
    first_unix = next((a[5:] for a in listen if a.startswith("unix:")), fallback_socket)
    return Path(first_unix).with_suffix(".token")


def tls_context(args) -> ssl.SSLContext | None:
    """The TCP listeners' TLS context, and the fingerprint a dashboard pins."""
    if not (args.tls_cert or args.tls_key):
        return None
    if not (args.tls_cert and args.tls_key):
        raise ValueError("--tls-cert and --tls-key go together")
    tls = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    tls.load_cert_chain(args.tls_cert, args.tls_key)
    print(f"robot-agent: TLS certificate {certificate_fingerprint(args.tls_cert)} (pin it on the dashboard)",
          flush=True)
    return tls


def main_lab(args) -> int:
    """A simulated lab: several robots in one world, each its own agent (docs/robot-agent.md)."""
    from .backends.sim.lab_agents import for_robot, robot_names, run_agents

    try:
        if args.backend != "sim":
            raise ValueError("--lab and --robots run simulated robots (--backend sim)")
        names = robot_names(args.robot, args.lab, args.robots)
        limits = Limits(max_v=args.max_speed, max_omega=args.max_turn, deadman_s=args.deadman)
        templates = args.listen or ([] if args.aido_fifos else ["unix:{robot}.sock"])
        listens = [[for_robot(a, name, k) for a in templates] for k, name in enumerate(names)]
        token_files = []
        for name, listen in zip(names, listens):
            if args.token_file is not None:  # {robot} in it: a token per robot; else one for all
                token_files.append(Path(str(args.token_file).replace("{robot}", name)))
            else:
                token_files.append(default_token_file(listen, f"{name}.sock"))
        tokens = [read_or_create(f) for f in token_files]
        tls = tls_context(args)
        backends = make_sim_backends(args, names)
    except (ValueError, OSError) as exc:
        print(f"robot-agent: {exc}", file=sys.stderr)
        return 2
    agents = [make_agent(b, t, limits) for b, t in zip(backends, tokens)]
    extra = []
    if args.aido_fifos:  # one endpoint per robot: DIR/NAME-in, DIR/NAME-out
        from .aido.endpoint import AidoEndpoint

        extra = [AidoEndpoint(agent, args.aido_fifos, name, steps=args.aido_steps, episodes=args.aido_episodes,
                              step_timeout=args.aido_timeout, seed=args.seed).run()
                 for agent, name in zip(agents, names)]
        for agent in agents:
            agent.hub.hold(CAMERA_STREAM, "aido")
    for name, token_file in zip(names, token_files):
        print(f"robot-agent: {name}: link token in {token_file}", flush=True)
    asyncio.run(run_agents(agents, listens, tls, extra))
    return 0


if __name__ == "__main__":
    sys.exit(main())
