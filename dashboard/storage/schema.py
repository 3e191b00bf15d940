"""The core tables (users, roles, sessions, tokens, audit, embed links, key-value metadata, the
admin's package settings)."""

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


# Tables added after version 1 are in their own MetaData, so that version 1's create_all stays
# the snapshot of the initial schema.
added_metadata = MetaData()

# What an admin chose for a package (docs/deploy.md, "Settings of a scaled-out dashboard"):
# every process on the database reads it; the settings file and environment are the boot-time
# defaults under it. ``revision`` is the table's change marker: the newest row has the highest.
package_settings = Table(
    "package_settings",
    added_metadata,
    Column("package", String(64), primary_key=True),
    Column("settings", Text, nullable=True),  # JSON of the saved values and settings_version; NULL: the file's
    Column("disabled", Boolean, nullable=False, default=False),  # disabled by an admin, for every process
    Column("revision", Integer, nullable=False),
    Column("updated_at", Float, nullable=False),
    Column("updated_by", String(128), nullable=False, default=""),
)


# The robots an account may see and use (issue 19: a course learner sees their own robot only).
# No row: every robot (each account made before, and every account made by an admin). ``robots``
# is a JSON list of robot names; an empty list: none.
robot_scopes = Table(
    "robot_scopes",
    added_metadata,
    Column("user_id", Integer, ForeignKey(users.c.id, ondelete="CASCADE"), primary_key=True),  # another MetaData's
    Column("robots", Text, nullable=False),
)


def _v1_initial(conn: Connection) -> None:
    # The table definitions of ``metadata`` are version 1's snapshot: a change to one of them
    # needs a frozen copy here and an ALTER in a new step.
    metadata.create_all(conn)


def _v2_package_settings(conn: Connection) -> None:
    package_settings.create(conn)


def _v3_robot_scopes(conn: Connection) -> None:
    robot_scopes.create(conn)


CORE_MIGRATIONS = [Migration(1, "initial schema", _v1_initial),
                   Migration(2, "package settings chosen by an admin, shared by every process", _v2_package_settings),
                   Migration(3, "robot scopes: accounts limited to some robots", _v3_robot_scopes)]
