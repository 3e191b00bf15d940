"""What the ROS backend settles before rclpy starts, to keep the agent small on a robot
(issue 18: the ROS-backed agent idles at <= 60 MiB; bench/ros_agent_memory.py measures it).

- rosidl_generator_py imports its code generator (lark, empy and rosidl_parser's grammar,
  ~3.5 MiB) with the first message type support, although a running node needs only its
  ``import_type_support``; it treats the generator as optional (an ImportError there is
  logged at debug level and the runtime part works without it). The agent never generates
  code in its own process (duckietown_msgs are built by a subprocess), so it says the generator
  is absent, through sys.modules (the import system's documented way to make an import fail).
- Fast DDS: a default XML profile in which histories allocate per sample and reuse (DYNAMIC_REUSABLE)
  instead of preallocating (~1 MiB less), unless the operator configured Fast DDS already.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

GENERATOR = "rosidl_generator_py.generate_py_impl"  # the part of rosidl_generator_py that needs lark and empy
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")
# Any of these means someone configured Fast DDS (or another middleware): leave it to them.
FASTDDS_SETTINGS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE",
                    "RMW_FASTRTPS_USE_QOS_FROM_XML", "RMW_FASTRTPS_PUBLICATION_MODE")
FASTDDS_RMW = ("", "rmw_fastrtps_cpp")
# Fast DDS also reads a default profile from the working directory
FASTDDS_CWD_PROFILES = ("DEFAULT_FASTRTPS_PROFILES.xml", "DEFAULT_FASTDDS_PROFILES.xml")


def skip_code_generator() -> bool:
    """Make rosidl_generator_py's code generator unimportable in this process, before anything
    imports rosidl_generator_py. True if it was done here (False: already imported or blocked)."""
    if "rosidl_generator_py" in sys.modules or GENERATOR in sys.modules:
        return False
    sys.modules[GENERATOR] = None
    return True


def use_fastdds_profile(environ=os.environ, cwd: Path | None = None) -> bool:
    """Point Fast DDS (rmw_fastrtps) at the agent's profile, before rclpy.init reads the
    environment. Nothing if the operator chose a profile, a publication mode or another
    middleware, or a default profile file sits in the working directory. True if set here."""
    if environ.get("RMW_IMPLEMENTATION", "") not in FASTDDS_RMW:
        return False
    if any(name in environ for name in FASTDDS_SETTINGS):
        return False
    folder = cwd or Path.cwd()
    if any((folder / name).exists() for name in FASTDDS_CWD_PROFILES):
        return False
    # Fast DDS 2.x reads FASTRTPS_..., 3.x FASTDDS_...; both point at the same file
    environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = environ["FASTDDS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)
    environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"  # else rmw_fastrtps overrides the histories' memory policy
    return True
