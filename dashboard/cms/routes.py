"""Generic routes for package contributions: pages (one document each), embed pages and
static files. REST blueprints and Socket.IO namespaces are mounted by the app factory."""

from __future__ import annotations

from flask import Blueprint, abort, make_response, render_template, request, send_from_directory
from flask_login import current_user

from ..auth.permissions import AccessDenied, public, require_dynamic
from ..state import state
from ..web.security import allow_framing_from

bp = Blueprint("cms", __name__)

RESERVED_IDS = {"api", "static", "embed", "login", "logout", "setup", "reauth", "healthz",
                "socket_io", "pkg"}


def _page_permission(pkg: str, page: str) -> str | None:
    found = state().registry.page(pkg, page)
    if found is None:
        return None
    package, page_def = found
    return package.manifest.permission_name(page_def.permission)


def _page_examples(embeddable_only: bool = False) -> list:
    registry = state().registry
    return [({"pkg": pkg.id, "page": page.id}, pkg.manifest.permission_name(page.permission))
            for pkg in registry.active() for page in pkg.manifest.pages
            if registry.page_available(pkg, page) is None and (page.embeddable or not embeddable_only)]


def _page_credential(embed: bool) -> str | None:
    """The credential an embedded page's own requests must carry: the one it was opened with in
    its URL (an embed grant, or a course's tab credential), never a session's."""
    if current_user.kind == "embed" or (embed and current_user.kind == "token"):
        return request.args.get("grant")
    return None


def _render_page(pkg_id: str, page_id: str, embed: bool):
    st = state()
    found = st.registry.page(pkg_id, page_id)
    if found is None:
        abort(404, f"no page {pkg_id}/{page_id}")
    package, page = found
    unavailable = st.registry.page_available(package, page)
    if unavailable:
        abort(404, f"{package.manifest.name} / {page.title} is not available: {unavailable}")
    if current_user.kind == "embed":
        link = current_user.embed
        if not embed or (link["package"], link["page"]) != (pkg_id, page_id):
            raise AccessDenied("this embed link is for another page")
    extra = st.registry.call(package, "dashboard_page_context", page=page_id) or {}
    template = f"{package.id}/{page.template or page.id + '.html'}"
    html = render_template(
        template, package=package, page=page, embed=embed,
        layout="embed.html" if embed else "base.html",
        grant=_page_credential(embed), **extra,
    )
    return html


@bp.route("/<pkg>/<page>")
@require_dynamic(_page_permission, _page_examples)
def page(pkg: str, page: str):
    return _render_page(pkg, page, embed=False)


@bp.route("/embed/<pkg>/<page>")
@require_dynamic(_page_permission, lambda: _page_examples(embeddable_only=True))
def embed_page(pkg: str, page: str):
    found = state().registry.page(pkg, page)
    if found is None or not found[1].embeddable:
        abort(404, f"{pkg}/{page} cannot be embedded")
    allow_framing_from(state().core_settings().embed_origins)
    resp = make_response(_render_page(pkg, page, embed=True))
    grant = request.args.get("grant")
    if grant and current_user.kind == "embed" and request.is_secure:
        # Inside a cross-site iframe over HTTPS, the page's own requests (streams, polling)
        # carry the grant as a partitioned third-party cookie.
        resp.set_cookie("rd_embed", grant, secure=True, httponly=True, samesite="None",
                        partitioned=True, max_age=int(current_user.embed["expires_at"] - current_user.embed["created_at"]))
    return resp


@bp.route("/static/pkg/<pkg>/<path:filename>")
@public
def package_static(pkg: str, filename: str):
    package = state().registry.packages.get(pkg)
    if package is None or not package.active:
        abort(404)
    return send_from_directory(package.static_dir, filename, max_age=3600)
