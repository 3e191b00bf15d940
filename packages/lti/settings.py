"""The package's settings (a form on the Packages page; ``[packages.lti]`` in settings.toml)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class Settings(BaseModel):
    learner_robots_max: int = Field(
        10, ge=0, le=500, title="Practice robots at most at once",
        description="simulated robots of 'per_learner' exercises (one per learner), each a robot-agent process")
    learner_robot_idle_s: float = Field(
        900, ge=2, le=86400, title="A practice robot stops after (s) unused",
        description="without an exercise page of its learner open (the page tells the dashboard while it is open)")
    learner_robot_fps: float = Field(8, ge=1, le=30, title="Camera frames per second of a practice robot")
    learner_robot_start_s: float = Field(30, ge=2, le=120, title="A practice robot must answer within (s)")
    learner_desktop: bool = Field(
        False, title="Course learners may use an exercise's desktop",
        description="the exercise desktop runs on this machine as the dashboard's own user, not isolated per "
                    "learner (its terminal reaches the dashboard's files): only for learners you trust with it")
