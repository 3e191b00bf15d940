"""Administration services: accounts, roles, API tokens, embed links, the audit log and the
installation's packages, with their rules (who may own what, what must exist, what the last
admin keeps). The core package's REST API and pages are adapters over them, through
``dashboard.api.admin``; errors are typed (``dashboard.errors``), never matched by text."""

from . import accounts, embeds, installation

__all__ = ["accounts", "embeds", "installation"]
