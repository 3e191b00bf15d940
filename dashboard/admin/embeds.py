"""Signed, short-lived embed links to one embeddable page (for course iframes)."""

from __future__ import annotations

from ..auth import embed_links, roles
from ..errors import Invalid, NotFound
from ..state import state
from ..web.public_url import external_url
from .accounts import record


def embeddable_pages() -> list[tuple[str, str, str]]:
    """(package, page, "Package / Page title") of every embeddable page of an active package."""
    return [(pkg.id, page.id, f"{pkg.manifest.name} / {page.title}")
            for pkg in state().registry.active() for page in pkg.manifest.pages if page.embeddable]


def list_links() -> list[dict]:
    return embed_links.list_links(state().db)


def create_link(by, package: str, page: str, role: str, ttl_s: float) -> tuple[str, str, dict]:
    """A link to ``package/page`` acting as ``role`` (never admin) for ``ttl_s`` seconds.
    Returns (the iframe URL, the grant, the link's record)."""
    st = state()
    found = st.registry.page(package, page)
    if found is None or not found[1].embeddable:
        raise Invalid(f"{package}/{page} is not an embeddable page", code="not_embeddable")
    if role == roles.ADMIN or not roles.role_exists(st.db, role):
        raise Invalid("choose an existing role other than admin", code="invalid_role")
    try:
        grant, link = embed_links.create(st.db, st.secret_key, package, page, role, ttl_s, by.name)
    except embed_links.EmbedLinkError as exc:
        raise Invalid(str(exc), code="invalid_embed_link") from exc
    record(by, "embed_create", link["id"], page=f"{package}/{page}", role=role)
    url = external_url("cms.embed_page", pkg=package, page=page, grant=grant)
    return url, grant, link


def revoke_link(by, link_id: str) -> None:
    try:
        embed_links.revoke(state().db, link_id)
    except embed_links.EmbedLinkError as exc:
        raise NotFound(f"embed link {link_id!r} not found") from exc
    record(by, "embed_revoke", link_id)
