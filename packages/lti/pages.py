"""The pages an exercise can open. A module of its own: the views and the grants name them at
load time, and the exercise definitions' models (exercises.py) are loaded only when a course
first reads an exercise (a robot's memory, issue 18)."""

from __future__ import annotations

from enum import Enum


class PageKind(str, Enum):
    drive = "drive"  # the camera view and the drive controls
    code = "code"  # code-server on the exercise folder
    desktop = "desktop"  # the VNC desktop with the exercise's tools
