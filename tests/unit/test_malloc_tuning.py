"""The worker's malloc settings (dashboard/server.py, tune_malloc), each in a fresh interpreter:
a fixed mmap threshold maps a camera-frame-sized block on its own (glibc's dynamic threshold had
the soak's heap fill with holes), and an operator's own choice is left alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from dashboard.server import MMAP_THRESHOLD

# allocates blocks of a camera frame's size (above the threshold, below glibc's default 128 KiB)
# and counts the blocks malloc mapped on their own (mallinfo2's hblks)
PROBE = f"""
import ctypes, json, sys
from dashboard.server import tune_malloc

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks",
                 "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
tuned = tune_malloc() if sys.argv[1] == "tune" else {{}}
before = libc.mallinfo2().hblks
blocks = [libc.malloc({MMAP_THRESHOLD} + 8 * 1024) for _ in range(20)]
mapped = libc.mallinfo2().hblks - before
for block in blocks:
    libc.free(block)
print(json.dumps({{"tuned": tuned, "mapped": mapped}}))
"""

pytestmark = pytest.mark.skipif(not os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc"), reason="glibc's malloc")


def probe(mode: str, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}
    out = subprocess.run([sys.executable, "-c", PROBE, mode], env={**clean, **env},
                         capture_output=True, text=True, timeout=60, check=True)
    return json.loads(out.stdout)


def test_a_frame_sized_block_gets_its_own_mapping_once_tuned():
    tuned = probe("tune")
    assert tuned["tuned"] == {"arenas": True, "mmap_threshold": True}
    assert tuned["mapped"] >= 15  # all but those a free chunk already in the heap could hold
    assert probe("default")["mapped"] == 0  # glibc's own threshold (128 KiB at first) keeps them in the heap


def test_an_operators_arena_limit_is_left_alone():
    for env in ({"MALLOC_ARENA_MAX": "4"}, {"GLIBC_TUNABLES": "glibc.malloc.arena_max=4"}):
        assert probe("tune", **env)["tuned"]["arenas"] is False, env


@pytest.mark.parametrize("env", [{"MALLOC_MMAP_THRESHOLD_": "1048576"},
                                 {"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=1048576"}])
def test_an_operators_threshold_is_left_alone(env):
    result = probe("tune", **env)
    assert result["tuned"]["mmap_threshold"] is False
    assert result["mapped"] == 0
