"""Where the ROS-backed agent's idle memory goes (issue 18 point 5: <= 60 MiB), step by step.

For each variant, a child runs under scripts/netns-run (needs root; LOCALHOST discovery, domain
42) and starts the agent the way `robot-agent --backend ros --robot duck` does, noting VmRSS and
PSS after each step of its start-up (the CLI's imports, the ROS backend module, rclpy, the
profile's message types, then the running agent: Fast DDS participant, node, endpoints). This
process then connects one link client (the dashboard's RobotLink, over the Unix socket), lets
the agent idle and samples it once a second (median), and splits the child's /proc/PID/smaps:
libraries by package, the malloc heap, Python's object arenas, thread stacks (found by each
thread's stack pointer in /proc/PID/task/TID/syscall) and other anonymous memory.

    .venv/bin/python bench/ros_agent_memory.py [--settle 10] [--samples 5] [--profile duckietown]
        [--variant LABEL:K=V,K=V ...] [--before DIR] [--code DIR] [--camera-hz 30]

DIR holds another checkout's robot_agent and robot_link (`git archive COMMIT robot_agent
robot_link | tar -x -C DIR`): --before measures it first, --code instead of this one.

A variant is environment for the agent (e.g. FASTDDS_DEFAULT_PROFILES_FILE=...,
MALLOC_ARENA_MAX=2); the first row is always the agent as it is.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

# The child (the agent) imports only what the agent itself does: the rest is imported where used.

ROOT = Path(__file__).resolve().parent.parent
ROS_ENV = {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "127.0.0.1"}
MAPPING = r"^([0-9a-f]+)-([0-9a-f]+) (\S+) \S+ \S+ \S+\s*(.*)$"
MIB = 1024.0


# -- the child: the agent's start-up, one step at a time -------------------------------------------
def own_memory() -> tuple[float, float]:
    values = {}
    for line in Path("/proc/self/smaps_rollup").read_text().splitlines()[1:]:
        key, _, rest = line.partition(":")
        values[key] = int(rest.split()[0])
    return values["Rss"] / MIB, values["Pss"] / MIB


def child(args) -> int:
    steps = []

    def step(name: str) -> None:
        rss, pss = own_memory()
        steps.append({"step": name, "rss_mib": round(rss, 1), "pss_mib": round(pss, 1), "modules": len(sys.modules)})

    step("interpreter (site, the ROS wheels' bootstrapper)")
    sys.path.insert(0, args.code)
    from robot_agent import cli

    step("robot_agent.cli and what it imports (asyncio, ssl, robot_link.protocol: msgspec, cbor2; "
         "pydantic in checkouts before msgspec)")
    argv = ["--backend", "ros", "--robot", "duck", "--ros-profile", args.profile,
            "--listen", f"unix:{args.socket}", "--token-file", args.token_file]
    import robot_agent.agent  # noqa: F401  (make_agent imports it)
    import robot_agent.backends.ros  # noqa: F401

    step("robot_agent.agent, robot_agent.backends.ros")
    try:  # what RosBackend does before it imports rclpy (absent in older checkouts)
        from robot_agent.backends import ros_memory
    except ImportError:
        pass
    else:
        ros_memory.skip_code_generator()
        getattr(ros_memory, "defer_imports", list)()  # numpy, PyYAML (absent in older checkouts)
        ros_memory.use_fastdds_profile()
    import rclpy  # noqa: F401  (the backend's first act)

    step("import rclpy")
    cli_args = cli.parser().parse_args(argv)
    backend = cli.make_backend(cli_args)
    step(f"RosBackend: the {args.profile} profile's message types")
    Path(args.steps).write_text(json.dumps(steps))

    def modules_later() -> None:  # what is loaded once the agent runs, for the report
        time.sleep(args.settle / 2)
        # a module deferred by ros_memory (a stand-in, not loaded) is not counted
        tops = sorted({name.split(".")[0] for name, module in list(sys.modules.items())
                       if not name.startswith("_") and type(module).__name__ != "DeferredModule"})
        Path(args.steps + ".modules").write_text(json.dumps(tops))

    threading.Thread(target=modules_later, daemon=True).start()
    if args.camera_hz:  # in this network namespace; ends with this process group
        import subprocess

        subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--camera-publisher",
                          "--camera-hz", str(args.camera_hz)])
    del backend  # cli.main builds its own, as the real agent does (the classes stay imported)
    return cli.main(argv)


def camera_publisher(hz: float) -> int:
    """A robot's camera: 40 KB CompressedImage frames at ``hz`` on the duckietown profile's topic."""
    import itertools

    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CompressedImage

    rclpy.init()
    node = rclpy.create_node("camera_node", namespace="duck")
    pub = node.create_publisher(CompressedImage, "/duck/camera_node/image/compressed",
                                QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                                           reliability=ReliabilityPolicy.BEST_EFFORT))
    frames = [bytes([k]) * 40_000 for k in range(2)]
    next_at = time.monotonic()
    for k in itertools.count():
        msg = CompressedImage(format="jpeg", data=frames[k % 2])
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
        next_at += 1 / hz
        time.sleep(max(0.0, next_at - time.monotonic()))
    return 0


# -- this process: start, link, sample, split ---------------------------------------------------------
def memory(pid: int) -> tuple[float, float]:
    values = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        key, _, rest = line.partition(":")
        values[key] = int(rest.split()[0])
    return values["Rss"] / MIB, values["Pss"] / MIB


def mappings(pid: int) -> list[dict]:
    import re

    out, current = [], None
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        m = re.match(MAPPING, line)
        if m:
            current = {"start": int(m.group(1), 16), "end": int(m.group(2), 16), "perm": m.group(3),
                       "path": m.group(4).strip(), "Rss": 0, "Pss": 0}
            out.append(current)
        elif current is not None and line.split(":")[0] in ("Rss", "Pss"):
            current[line.split(":")[0]] = int(line.split()[1])
    return out


def stack_pointers(pid: int) -> dict[int, str]:
    """Thread stack pointer -> thread name (from the blocked system call each idle thread is in)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            fields = Path(f"/proc/{pid}/task/{tid}/syscall").read_text().split()
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
        except OSError:
            continue
        if len(fields) >= 9:
            out[int(fields[-2], 16)] = name
    return out


def library_group(path: str) -> str:
    name = os.path.basename(path)
    if path.startswith("/dev/shm/"):
        return "Fast DDS shared-memory segments (/dev/shm)"
    if "/numpy" in path:
        return "numpy (+ OpenBLAS, gfortran)"
    if "/pydantic_core/" in path:
        return "pydantic_core"
    if "/msgspec/" in path:
        return "msgspec"
    if "libcrypto" in name or "libssl" in name:
        return "OpenSSL (libcrypto, libssl: asyncio imports ssl)"
    if "libfastrtps" in name or "libfastcdr" in name or "foonathan" in name:
        return "Fast DDS (libfastrtps, libfastcdr)"
    if "libpython" in name or "/lib-dynload/" in path or "/lib/python3" in path and "site-packages" not in path:
        return "Python (libpython, stdlib extensions)"
    if "site-packages/" in path or "/.venv/lib/" in path or "/opt/ros/" in path:
        return "ROS 2 libraries (rcl, rmw, typesupport, rclpy, ...) and other wheels"
    if name.startswith(("libstdc++", "libc.", "libm.", "ld-linux", "libgcc")):
        return "C/C++ runtime (libc, libstdc++, libm)"
    return "other files"


def split(pid: int) -> dict[str, float]:
    """RSS by kind of memory, MiB."""
    import collections

    maps = mappings(pid)
    stacks = stack_pointers(pid)
    kinds: collections.Counter = collections.Counter()
    for i, m in enumerate(maps):
        path, size = m["path"], m["end"] - m["start"]
        if path.startswith("/"):
            kind = library_group(path)
        elif path == "[heap]":
            kind = "malloc main heap ([heap], brk)"
        elif path.startswith("["):
            kind = "main thread stack, vdso" if path in ("[stack]", "[vdso]", "[vvar]") else path
        elif any(m["start"] <= sp < m["end"] for sp in stacks):
            kind = "thread stacks (pages touched)"
        elif m["start"] % (64 << 20) == 0 and "rw" in m["perm"] and (
                size == 64 << 20 or (i + 1 < len(maps) and maps[i + 1]["start"] == m["end"]
                                     and maps[i + 1]["perm"].startswith("---")
                                     and maps[i + 1]["end"] - m["start"] == 64 << 20)):
            kind = "malloc thread arenas (64 MiB reservations)"
        else:  # Python's 1 MiB object arenas merge with neighbouring mappings: not told apart
            kind = "other anonymous (Python object arenas, mmap'd malloc blocks)"
        kinds[kind] += m["Rss"]
    return {k: round(v / MIB, 1) for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])}


def run_variant(label: str, env: dict, args, folder: Path, code: str) -> dict:
    import signal
    import statistics
    import subprocess

    sys.path.insert(0, str(ROOT))
    from dashboard.robots.link import RobotLink

    sock, token, steps = folder / f"{label}.sock", folder / f"{label}.token", folder / f"{label}.steps"
    argv = [str(ROOT / "scripts" / "netns-run"), sys.executable, str(Path(__file__).resolve()), "--child",
            "--code", code, "--profile", args.profile, "--socket", str(sock), "--token-file", str(token),
            "--steps", str(steps), "--settle", str(args.settle), "--camera-hz", str(args.camera_hz)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env={**os.environ, **ROS_ENV, **env})
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(l.rstrip()) for l in proc.stdout], daemon=True).start()
    try:
        deadline = time.time() + 90
        while not any(" ready on " in l for l in list(lines)):
            if proc.poll() is not None or time.time() > deadline:
                raise RuntimeError(f"{label}: the agent did not start:\n" + "\n".join(lines[-30:]))
            time.sleep(0.05)
        link = RobotLink(f"unix:{sock}", token.read_text().strip(), "ros-agent-memory")
        link.subscribe("telemetry")
        frames = []
        if args.camera_hz:
            link.subscribe("camera/front", lambda data: frames.append(len(data.payload)))
        link.start()
        try:
            if not link.wait_online(15):
                raise RuntimeError(f"{label}: the agent did not answer: {link.last_error}")
            at_start = memory(proc.pid)[0]
            time.sleep(args.settle)
            rss, pss = [], []
            for _ in range(args.samples):
                r, p = memory(proc.pid)
                rss.append(r)
                pss.append(p)
                time.sleep(1)
            threads = len(os.listdir(f"/proc/{proc.pid}/task"))
            kinds = split(proc.pid)
        finally:
            link.stop()
        modules_file = Path(str(steps) + ".modules")
        modules = json.loads(modules_file.read_text()) if modules_file.exists() else []
        return {"label": label, "code": code, "env": env, "steps": json.loads(steps.read_text()),
                "rss_when_linked_mib": round(at_start, 1), "camera_frames_received": len(frames),
                "rss_mib": round(statistics.median(rss), 1), "rss_max_mib": round(max(rss), 1),
                "pss_mib": round(statistics.median(pss), 1), "threads": threads, "split": kinds,
                "heavy_modules": [m for m in modules if m in ("numpy", "lark", "em", "pydantic", "msgspec", "cbor2",
                                                               "psutil", "yaml", "statistics")]}
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def parse_variant(text: str) -> tuple[str, dict]:
    label, _, assignments = text.partition(":")
    env = dict(a.split("=", 1) for a in assignments.split(",") if a)
    return label, env


def report(results: list[dict]) -> None:
    print("\n| variant | RSS when linked (MiB) | RSS median after settling | max | PSS | threads | camera frames "
          "received | heavy modules loaded |\n|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['label']} | {r['rss_when_linked_mib']} | {r['rss_mib']} | {r['rss_max_mib']} | {r['pss_mib']} | "
              f"{r['threads']} | {r['camera_frames_received']} | {', '.join(r['heavy_modules']) or '-'} |")
    for r in results:
        print(f"\n{r['label']}: start-up steps (RSS MiB, +added)\n\n| step | RSS | + | PSS |\n|---|---|---|---|")
        last = 0.0
        for s in r["steps"] + [{"step": "the agent running: participant, node, endpoints, one link client, idle",
                                "rss_mib": r["rss_mib"], "pss_mib": r["pss_mib"]}]:
            print(f"| {s['step']} | {s['rss_mib']} | +{s['rss_mib'] - last:.1f} | {s['pss_mib']} |")
            last = s["rss_mib"]
        print(f"\n{r['label']}: RSS by kind at the end (MiB)\n\n| kind | RSS |\n|---|---|")
        for kind, mib in r["split"].items():
            if mib >= 0.1:
                print(f"| {kind} | {mib} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settle", type=float, default=10, help="seconds idle before sampling")
    parser.add_argument("--samples", type=int, default=5, help="one per second")
    parser.add_argument("--profile", default="duckietown", choices=["duckietown", "generic"])
    parser.add_argument("--variant", action="append", default=[], metavar="LABEL:K=V,K=V",
                        help="also measure with this environment (repeatable)")
    parser.add_argument("--code", default=str(ROOT), help="the checkout whose robot_agent to run")
    parser.add_argument("--before", metavar="DIR", help="first measure the robot_agent of this checkout (e.g. an "
                        "earlier commit's robot_agent and robot_link, from git archive)")
    parser.add_argument("--camera-hz", type=float, default=0,
                        help="also publish 40 KB camera frames at this rate, forwarded to the link client "
                             "(memory under load; --settle is then the load's duration)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--camera-publisher", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--socket", help=argparse.SUPPRESS)
    parser.add_argument("--token-file", help=argparse.SUPPRESS)
    parser.add_argument("--steps", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.camera_publisher:
        return camera_publisher(args.camera_hz)
    if args.child:
        return child(args)
    if os.geteuid() != 0:
        print("needs root (scripts/netns-run: unshare -n)", file=sys.stderr)
        return 2
    import tempfile

    results = []
    runs = [("before", {}, args.before)] if args.before else []
    runs += [("as is", {}, args.code)] + [(*parse_variant(v), args.code) for v in args.variant]
    with tempfile.TemporaryDirectory(prefix="ros-agent-memory-") as tmp:
        for label, env, code in runs:
            results.append(run_variant(label.replace(" ", "_"), env, args, Path(tmp), code))
    print(json.dumps({"at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "load": os.getloadavg(),
                      "code": args.code, "profile": args.profile, "camera_hz": args.camera_hz, "results": results},
                     indent=2))
    report(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
