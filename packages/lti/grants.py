"""What a learner's exercise grant holds: the permissions the exercise's pages need (camera
view and driving for ``drive``, the IDE for ``code`` and ``desktop``, running its check), within
the role an admin chose for the platform's learners (the ceiling), and nothing else: deny by
default. Each (platform, exercise) has a role of its own, kept by this package (rewritten at
every launch, so an edit on the roles page does not widen it), and each learner an account per
exercise with that role, so their tab credential, IDE instances, workspace and audit entries
are that exercise's only."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dashboard.api import Invalid, admin

from .pages import PageKind

if TYPE_CHECKING:  # exercises.py is loaded when a course reads an exercise
    from .exercises import Exercise

ALWAYS = ("lti.learn",)  # open the exercise, run its check
PAGE_PERMISSIONS = {
    PageKind.drive: ("camera.view", "teleop.view", "teleop.drive"),
    PageKind.code: ("ide.view", "ide.code"),
    PageKind.desktop: ("ide.view", "ide.desktop"),
}


@dataclass(frozen=True)
class Grant:
    role: str
    permissions: frozenset[str]  # what the learner's credential holds
    withheld: frozenset[str]  # declared by the exercise, but not in the platform's learner role
    turned_off: frozenset[str] = frozenset()  # declared, but off on this dashboard (the host desktop)


def declared(exercise: Exercise) -> set[str]:
    wanted = set(ALWAYS)
    for page in exercise.pages:
        wanted.update(PAGE_PERMISSIONS[page])
    return wanted


def role_name(platform_id: int, exercise_id: str) -> str:
    """Role names are short (32 characters): a digest of the platform and exercise."""
    return "lti-" + hashlib.sha256(f"{platform_id}\n{exercise_id}".encode()).hexdigest()[:12]


HOST_DESKTOP = ("ide.desktop",)  # the exercise desktop runs as the dashboard's user: off unless allowed


def ensure(platform: dict, exercise: Exercise, learner_desktop: bool = False) -> Grant:
    """The exercise's role for this platform's learners, created or brought up to date; the
    desktop only with the package's ``learner_desktop`` setting (it is not isolated per learner)."""
    known = {p["name"] for p in admin.accounts.permission_catalogue()}
    ceiling = set(admin.accounts.get_role(platform["learner_role"])["permissions"])
    wanted = declared(exercise) & known  # a page of a package that is not installed: nothing to grant
    turned_off = set() if learner_desktop else wanted & set(HOST_DESKTOP)
    wanted -= turned_off
    granted, withheld = wanted & ceiling, wanted - ceiling
    name = role_name(platform["id"], exercise.id)
    if not admin.accounts.role_exists(name):
        try:
            admin.accounts.create_role(None, name, f"LTI exercise {exercise.id} for {platform['issuer']} "
                                                   "(kept by the lti package)")
        except Invalid:
            if not admin.accounts.role_exists(name):  # not a launch that made it at the same time
                raise
    if set(admin.accounts.get_role(name)["permissions"]) != granted:
        admin.accounts.set_role_permissions(None, name, sorted(granted))
    return Grant(name, frozenset(granted), frozenset(withheld), frozenset(turned_off))
