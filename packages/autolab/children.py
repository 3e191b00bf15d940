"""The Autolab's long-lived children (process agents, the rerun viewer) start through the
dashboard's one child starter (``dashboard.api.start_child``, dashboard/children.py): they end
with the dashboard, even when it is killed with SIGKILL, and not with the job or request thread
that started them, so a lost agent keeps neither its robot's pipes nor a viewer its port."""

from __future__ import annotations

from dashboard.api import start_child as start

__all__ = ["start"]
