"""The core tables (users, roles, sessions, tokens, audit, embed links, key-value metadata)."""

from sqlalchemy import (
    Boolean,
    Column,
    Connection,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    String,
    Table,
    Text,
)

from .migrations import Migration

metadata = MetaData()

meta = Table(
    "meta",
    metadata,
    Column("key", String(128), primary_key=True),
    Column("value", Text, nullable=False),
)

users = Table(
    "users",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", String(64), unique=True, nullable=False),
    Column("display_name", String(128), nullable=False, default=""),
    Column("password_hash", String(256), nullable=False),
    Column("role", String(64), ForeignKey("roles.name"), nullable=False),
    Column("created_at", Float, nullable=False),
)

roles = Table(
    "roles",
    metadata,
    Column("name", String(64), primary_key=True),
    Column("description", String(256), nullable=False, default=""),
    Column("builtin", Boolean, nullable=False, default=False),
)

role_permissions = Table(
    "role_permissions",
    metadata,
    Column("role", String(64), ForeignKey("roles.name", ondelete="CASCADE"), primary_key=True),
    Column("permission", String(128), primary_key=True),
)

# Permissions whose default grants were applied once; an admin's later removal sticks.
permission_seeds = Table(
    "permission_seeds",
    metadata,
    Column("permission", String(128), primary_key=True),
)

sessions = Table(
    "sessions",
    metadata,
    Column("id", String(64), primary_key=True),
    Column("user_id", Integer, ForeignKey("users.id", ondelete="CASCADE"), nullable=False),
    Column("created_at", Float, nullable=False),
    Column("auth_at", Float, nullable=False),
    Column("last_seen", Float, nullable=False),
    Column("expires_at", Float, nullable=False),
    Column("revoked", Boolean, nullable=False, default=False),
    Column("ip", String(64), nullable=False, default=""),
)

api_tokens = Table(
    "api_tokens",
    metadata,
    Column("id", String(32), primary_key=True),
    Column("user_id", Integer, ForeignKey("users.id", ondelete="CASCADE"), nullable=False),
    Column("name", String(128), nullable=False, default=""),
    Column("role", String(64), ForeignKey("roles.name"), nullable=False),
    Column("secret_hash", String(128), nullable=False),
    Column("created_at", Float, nullable=False),
    Column("expires_at", Float, nullable=True),
    Column("last_used_at", Float, nullable=True),
    Column("revoked_at", Float, nullable=True),
)

audit_log = Table(
    "audit_log",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("at", Float, nullable=False),
    Column("actor", String(128), nullable=False),
    Column("action", String(64), nullable=False),
    Column("target", String(256), nullable=False, default=""),
    Column("ok", Boolean, nullable=False, default=True),
    Column("ip", String(64), nullable=False, default=""),
    Column("detail", Text, nullable=False, default="{}"),
)

embed_links = Table(
    "embed_links",
    metadata,
    Column("id", String(32), primary_key=True),
    Column("package", String(64), nullable=False),
    Column("page", String(64), nullable=False),
    Column("role", String(64), ForeignKey("roles.name"), nullable=False),
    Column("created_by", String(64), nullable=False),
    Column("created_at", Float, nullable=False),
    Column("expires_at", Float, nullable=False),
    Column("revoked", Boolean, nullable=False, default=False),
)


def _v1_initial(conn: Connection) -> None:
    # While version 1 is the only step, the table definitions above are its snapshot. When the
    # schema changes, freeze these definitions inside this step and add version 2 (ALTER ...).
    metadata.create_all(conn)


CORE_MIGRATIONS = [Migration(1, "initial schema", _v1_initial)]
