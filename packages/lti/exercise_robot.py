"""Which robot a learner of an exercise gets, and so the robots their account may see (its robot
scope): a ``per_learner`` exercise, their own practice robot (learner_robots.py); a ``shared``
one, the exercise's named robot (else the first linked robot that is nobody's practice robot),
which every learner of it sees and one browser tab at a time drives (the teleop lease); an
exercise without a Drive page (or whose grant withholds it), none."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .pages import PageKind
from .learner_robots import Full, LearnerRobots, StartFailed

if TYPE_CHECKING:
    from .exercises import Exercise

NO_ROBOT = "No robot is connected to this dashboard yet: ask the course staff."


@dataclass(frozen=True)
class Choice:
    shown: str | None  # "per_learner" | "shared": the exercise page has a Drive section; None: none
    robot: str | None = None  # the robot its Drive page shows; None while there is none
    scope: tuple[str, ...] = ()  # the robots the learner's account may see
    problem: str | None = None  # why there is no robot now, for the learner


def choose(package, learners: LearnerRobots, exercise: Exercise, account: str, permissions) -> Choice:
    if PageKind.drive not in exercise.pages or "teleop.view" not in permissions:
        return Choice(None)
    spec = exercise.robot
    if spec.sharing == "per_learner":
        name = learners.name_for(account)
        try:
            learners.ensure(account)
        except Full as exc:
            return Choice("per_learner", None, (name,), str(exc))
        except StartFailed as exc:
            package.log.error("practice robot %s for %s: %s", name, account, exc)
            return Choice("per_learner", None, (name,), "Your practice robot could not start: ask the course staff.")
        return Choice("per_learner", name, (name,))
    linked = [link.name for link in package.robots.links] if package.robots else []
    name = spec.name or next((n for n in linked if not learners.owns(n)), None)
    if name is None:
        return Choice("shared", None, (), NO_ROBOT)
    if name not in linked:
        return Choice("shared", None, (name,), f"The robot {name} is not connected now: ask the course staff.")
    return Choice("shared", name, (name,))
