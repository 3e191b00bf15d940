"""What the ROS backend settles before rclpy starts, to keep the agent small on a robot
(issue 18: the ROS-backed agent idles at <= 60 MiB; bench/ros_agent_memory.py measures it).

- rosidl_generator_py imports its code generator (lark, empy and rosidl_parser's grammar,
  ~3.5 MiB) with the first message type support, although a running node needs only its
  ``import_type_support``; it treats the generator as optional (an ImportError there is
  logged at debug level and the runtime part works without it). The agent never generates
  code in its own process (duckietown_msgs are built by a subprocess), so it says the generator
  is absent, through sys.modules (the import system's documented way to make an import fail).
- numpy and PyYAML (~14 MiB together): rclpy's message modules ``import numpy`` for the
  fixed-size arrays of some types (every Jazzy service's ServiceEventInfo, sensor_msgs'
  CameraInfo, which its package's ``__init__`` imports), and rclpy.parameter imports PyYAML for
  parameter files, although an agent bridging the Duckietown topics never builds such a message
  nor reads such a file (the IMU, whose covariances are fixed arrays, is read from its bytes:
  ros_imu.py). They are deferred: the module is loaded on its first use, not at import.
- Fast DDS: a default XML profile in which histories allocate per sample and reuse (DYNAMIC_REUSABLE)
  instead of preallocating (~1 MiB less), unless the operator configured Fast DDS already.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import threading
import types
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


DEFERRED = ("numpy", "yaml")


_standing_in: list[str] = []


class DeferredModule(types.ModuleType):
    """Stands in ``sys.modules`` for a module not imported yet: ``import name`` binds it without
    loading anything, and the first attribute read (``numpy.zeros``) imports the real module,
    which then takes its place in ``sys.modules`` and lends this stand-in its attributes.

    Only for a window in which nothing imports a submodule (``import numpy.linalg`` would load
    the real package to read its ``__path__``, and the import system would then run that
    submodule a second time): rclpy's import and the node's start, whose modules only say
    ``import numpy`` and ``import yaml``; stop_deferring() ends it. A broken install fails at
    the first use, not at import, and every read retries the import until it succeeds.

    Not importlib.util.LazyLoader: on Python 3.11 ``import numpy`` of a module already in
    sys.modules reads its ``__spec__``, which makes a LazyLoader module load at once."""

    def __init__(self, name: str, spec):
        super().__init__(name)
        self.__spec__ = spec  # what the import system reads; no __path__: a submodule needs the real one
        self.__loader__ = spec.loader
        self.__dict__["_lock"] = threading.Lock()

    def __getattr__(self, attr: str):  # only for attributes not set: everything but the above
        name = self.__name__
        with self.__dict__["_lock"]:
            real = sys.modules.get(name)  # None: absent, or blocked (the import then says so)
            if real is None or real is self:
                if real is self:
                    del sys.modules[name]
                try:
                    real = importlib.import_module(name)
                except BaseException:
                    if real is self:
                        sys.modules.setdefault(name, self)
                    raise
            self.__dict__.update(real.__dict__)
        return getattr(real, attr)


def defer_imports(names=DEFERRED) -> list[str]:
    """Put a DeferredModule in sys.modules for each installed module of ``names`` that nothing
    imported yet, until stop_deferring(). Returns the names deferred here."""
    deferred = []
    for name in names:
        if name in sys.modules:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None:
            continue
        sys.modules[name] = DeferredModule(name, spec)
        deferred.append(name)
    _standing_in.extend(deferred)
    return deferred


def stop_deferring() -> None:
    """End the window: a later ``import numpy`` (or of a submodule) is an ordinary import. The
    modules that imported a stand-in keep it; it lends them the real module on first use."""
    while _standing_in:
        name = _standing_in.pop()
        if isinstance(sys.modules.get(name), DeferredModule):
            del sys.modules[name]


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
