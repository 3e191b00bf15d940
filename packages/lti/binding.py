"""Binding an OIDC login to the browser that started it (against login CSRF: someone handing
their own launch form to another person, who would then work as them).

Two ways, chosen at login initiation:

- ``storage``: the platform offers LTI *client-side postMessage storage* (it sends
  ``lti_storage_target``). The tool's page stores the state in the platform's frame before the
  redirect and reads it back at launch; only the browser that started the login has it. This
  works in a frame with third-party cookies blocked (the platform's storage is first-party there).
- ``cookie``: a state cookie (``SameSite=None; Secure; HttpOnly``, one per login, on the launch
  path). Where the browser does not send it back (cookies blocked in frames, plain HTTP on
  another host), the launch is not accepted: the learner gets a button that starts the login
  again in a new window, where the cookie is first-party."""

from __future__ import annotations

import hashlib

STORAGE, COOKIE = "storage", "cookie"
STORAGE_TARGET_MAX = 100


def storage_target(value: str | None) -> str | None:
    """The platform's storage frame name (``_parent`` or a frame of the course page), or None."""
    if not value or len(value) > STORAGE_TARGET_MAX or any(c in value for c in "<>\"'\\"):
        return None
    return value


def cookie_name(state: str) -> str:
    """One cookie per login (two course frames logging in at once do not overwrite each other)."""
    return "rd_lti_" + hashlib.sha256(state.encode()).hexdigest()[:16]


def storage_key(state: str) -> str:
    return f"state_{state}"
