"""A simulated lab in one process: every robot of one SimLab is its own Agent (its own link
listeners, token, safety and deadman), all sharing the lab's world, clock and lights."""

from __future__ import annotations

import asyncio
import logging
import signal
import ssl

from robot_link.addresses import parse_listen

log = logging.getLogger("robot_agent.lab")
MAX_ROBOTS = 20


def robot_names(robot: str, lab: int | None, robots: str | None) -> list[str]:
    """``--robots a,b,c``, or ``--lab N``: ROBOT, ROBOT2, ..., ROBOTN; else just ROBOT."""
    if robots is not None:
        names = [n.strip() for n in robots.split(",")]
        if not all(names) or len(set(names)) != len(names):
            raise ValueError("--robots must be distinct names separated by commas")
    elif lab is not None:
        if not 1 <= lab <= MAX_ROBOTS:
            raise ValueError(f"--lab must be between 1 and {MAX_ROBOTS} robots")
        names = [robot] + [f"{robot}{k}" for k in range(2, lab + 1)]
    else:
        names = [robot]
    if len(names) > MAX_ROBOTS:
        raise ValueError(f"a lab holds at most {MAX_ROBOTS} robots")
    return names


def for_robot(address: str, robot: str, index: int) -> str:
    """One robot's listen address: ``{robot}`` replaced by its name; a TCP address without it
    gives robot ``index`` (from 0) the port plus ``index``; a Unix path needs ``{robot}``."""
    if "{robot}" in address:
        return address.replace("{robot}", robot)
    kind, where = parse_listen(address)
    if index == 0:
        return address
    if kind == "tcp":
        host, port = where
        if port + index > 65535:
            raise ValueError(f"--listen {address}: no port {port + index} for robot {robot}")
        return f"tcp:[{host}]:{port + index}" if ":" in host else f"tcp:{host}:{port + index}"
    raise ValueError(f"--listen {address}: several robots need {{robot}} in a Unix socket path")


async def run_agents(agents: list, listens: list[list[str]], tls: ssl.SSLContext | None = None,
                     extra=()) -> None:
    """Start every agent on its addresses; on SIGINT/SIGTERM stop them all (each stops its
    robot first)."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    started = []
    try:
        for agent, listen in zip(agents, listens):
            await agent.start(listen, tls)
            started.append(agent)
            print(f"robot-agent {agent.backend.robot} ({agent.backend.kind}) ready on {', '.join(listen)}", flush=True)
        extra_tasks = [asyncio.create_task(coro) for coro in extra]
        print(f"robot-agent lab ready: {len(agents)} robots", flush=True)
        try:
            await stop.wait()
        finally:
            for task in extra_tasks:
                task.cancel()
            await asyncio.gather(*extra_tasks, return_exceptions=True)
    finally:
        for agent in started:
            agent.safety.stop_all()
            agent.backend.apply_velocity(0.0, 0.0)
        await asyncio.gather(*(agent.stop() for agent in started), return_exceptions=True)
        log.info("lab stopped; robots stopped")
