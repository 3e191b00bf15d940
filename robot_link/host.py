"""The health of the machine the agent runs on (a Raspberry Pi, a Jetson, a laptop), for the
dashboard's diagnostics: CPU, memory, disk, temperatures, throttling, network, uptime."""

from __future__ import annotations

import time
from pathlib import Path

import psutil

# Raspberry Pi firmware: bit 0 under-voltage now, 1 frequency capped, 2 throttled, 3 soft
# temperature limit; bits 16-19 the same "has occurred since boot".
_PI_THROTTLED = Path("/sys/devices/platform/soc/soc:firmware/get_throttled")
_PI_FLAGS = {0: "under_voltage", 1: "frequency_capped", 2: "throttled", 3: "soft_temperature_limit"}


def throttling() -> dict | None:
    try:
        value = int(_PI_THROTTLED.read_text().strip(), 16)
    except (OSError, ValueError):
        return None  # not a Raspberry Pi (Jetson exposes no single flag file)
    return {"now": [n for b, n in _PI_FLAGS.items() if value & (1 << b)],
            "since_boot": [n for b, n in _PI_FLAGS.items() if value & (1 << (b + 16))], "raw": value}


def temperatures() -> dict[str, float]:
    out = {}
    try:
        sensors = psutil.sensors_temperatures()
    except (AttributeError, OSError):
        return out
    for chip, entries in sensors.items():
        for i, e in enumerate(entries):
            out[f"{chip}/{e.label or i}"] = round(e.current, 1)
    return out


def wireless() -> dict[str, dict]:
    """Link quality per wireless interface, from /proc/net/wireless (absent without Wi-Fi)."""
    out = {}
    try:
        lines = Path("/proc/net/wireless").read_text().splitlines()[2:]
    except OSError:
        return out
    for line in lines:
        name, _, rest = line.partition(":")
        fields = rest.split()
        if len(fields) >= 3:
            out[name.strip()] = {"link": float(fields[1].rstrip(".")), "level_dbm": float(fields[2].rstrip("."))}
    return out


def disk() -> dict:
    """The host's root file system."""
    usage = psutil.disk_usage("/")
    return {"path": "/", "total": usage.total, "used": usage.used, "percent": usage.percent}


def host_health() -> dict:
    vm = psutil.virtual_memory()
    stats = psutil.net_if_stats()
    return {
        "at": time.time(),
        "cpu": {"percent": psutil.cpu_percent(interval=None), "per_core": psutil.cpu_percent(interval=None, percpu=True),
                "count": psutil.cpu_count()},
        "memory": {"total": vm.total, "available": vm.available, "percent": vm.percent},
        "disk": disk(),
        "temperatures": temperatures(),
        "throttling": throttling(),
        "network": {name: {"up": s.isup, "speed_mbps": s.speed} for name, s in stats.items()},
        "wireless": wireless(),
        "uptime_s": round(time.time() - psutil.boot_time(), 1),
    }
