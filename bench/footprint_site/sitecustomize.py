"""For bench/footprint.py --robot-install: makes the modules named in FOOTPRINT_UNINSTALLED
(comma-separated) unimportable, as on a robot installed without the bench, scale and test
extras (their libraries are optional imports of python-engineio and python-socketio, which
load them whenever they are installed). Bench-only."""

import os
import sys

for _name in filter(None, os.environ.get("FOOTPRINT_UNINSTALLED", "").split(",")):
    sys.modules[_name] = None  # the import system's documented "not importable" marker
