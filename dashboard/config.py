"""Layered configuration: defaults < settings file in the data dir < environment < CLI.

The settings file is ``<data_dir>/settings.toml``. Environment variables use the prefix
``DASHBOARD_`` and ``__`` for nesting (``DASHBOARD_PROXY_FIX__X_PREFIX=1``,
``DASHBOARD_PACKAGES__CORE__SITE_NAME=Lab``). Package settings live under ``[packages.<id>]``
and are validated by each package's own settings model (see dashboard/cms).
"""

from __future__ import annotations

import os
import secrets
import tempfile
import tomllib
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_serializer, field_validator, model_validator

SETTINGS_FILE = "settings.toml"
SECRET_FILE = "secret_key"


def default_data_dir() -> Path:
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "robot-dashboard"


class ProxyFixConfig(BaseModel):
    """How many proxies in front of the dashboard set each X-Forwarded-* header (0 = trust none)."""

    model_config = ConfigDict(extra="forbid")
    x_for: int = Field(0, ge=0, le=5)
    x_proto: int = Field(0, ge=0, le=5)
    x_host: int = Field(0, ge=0, le=5)
    x_port: int = Field(0, ge=0, le=5)
    x_prefix: int = Field(0, ge=0, le=5)

    @property
    def enabled(self) -> bool:
        return any((self.x_for, self.x_proto, self.x_host, self.x_port, self.x_prefix))


class RobotLinkSettings(BaseModel):
    """How to reach one robot across a network: whom to trust, and its own token."""

    model_config = ConfigDict(extra="forbid")
    fingerprint: str | None = Field(None, description="Pinned SHA-256 fingerprint of the agent's certificate")
    ca_file: Path | None = Field(None, description="CA that signs the agent's certificate (instead of robot_tls_ca)")
    server_name: str | None = Field(None, description="Name the CA-signed certificate must carry; default the host")
    token_file: Path | None = Field(None, description="This robot's link token (instead of robot_token_file)")

    @field_validator("fingerprint")
    @classmethod
    def _canonical(cls, value: str | None) -> str | None:
        from robot_link.tls import normalize

        return None if value is None else normalize(value)


class Config(BaseModel):
    """Everything the dashboard process needs to boot. Validated once at start, by
    ``load_config``: only that reads the environment and the settings file (with
    pydantic-settings, which the serving worker, handed a validated Config, never loads)."""

    model_config = ConfigDict(extra="forbid")

    data_dir: Path = Field(default_factory=default_data_dir)
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    public_url: str | None = Field(
        None, description="Base URL people use to reach the dashboard, for printed links"
    )
    database_url: str | None = Field(
        None, description="SQLAlchemy URL: sqlite:///FILE or postgresql+psycopg://...; default SQLite in data_dir")
    secret_key: str | None = Field(None, description="Session signing key; default: generated file")
    safe_mode: bool = Field(False, description="Load bundled packages only")
    async_mode: Literal["threading", "gevent", "eventlet"] = "threading"
    proxy_fix: ProxyFixConfig = Field(default_factory=ProxyFixConfig)
    max_request_bytes: int = Field(1_048_576, ge=1024)
    rate_limit_storage: str = "memory://"
    message_queue: str | None = Field(
        None, description="Redis URL (redis://host:port/db) shared by several dashboard processes: "
                          "Socket.IO events emitted in one process reach the clients of every process")
    packages_dir: Path | None = Field(None, description="Extra folder packages; default data_dir/packages")
    disabled_packages: list[str] = Field(default_factory=list)
    packages: dict[str, dict[str, Any]] = Field(default_factory=dict)
    robots: list[str] = Field(default_factory=list, description="Robot agent link addresses")
    robot_token_file: Path | None = None
    robot_tls_ca: Path | None = Field(None, description="CA certificate: TCP robot links use TLS and verify the agent")
    robot_links: dict[str, RobotLinkSettings] = Field(
        default_factory=dict, description="Per-robot link settings, keyed by the robot's address")
    log_level: Literal["debug", "info", "warning", "error"] = "info"

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, value: str | None) -> str | None:
        if value is None:
            return None
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError

        try:
            backend = make_url(value).get_backend_name()
        except ArgumentError:
            raise ValueError("not a database URL (sqlite:///FILE or postgresql+psycopg://USER@HOST/DB)") from None
        if backend not in ("sqlite", "postgresql"):
            raise ValueError(f"{backend!r} is not supported: use sqlite:///FILE or postgresql+psycopg://...")
        return value

    @field_validator("message_queue")
    @classmethod
    def _redis_url(cls, value: str | None) -> str | None:
        if value is not None and not value.startswith(("redis://", "rediss://")):
            raise ValueError("give a Redis URL: redis://HOST:PORT/DB (rediss:// with TLS)")
        return value

    @field_serializer("database_url", "message_queue", "rate_limit_storage")
    def _without_password(self, value: str | None) -> str | None:
        """Shown (``dashboard config``, support bundles) without the password in the URL."""
        return None if value is None else _hide_password(value)

    def secret_values(self) -> set[str]:
        """Values to hide wherever configuration is shown: the signing key and the passwords
        in the URLs of the database, the message queue and the rate limit storage."""
        values = {self.secret_key} if self.secret_key else set()
        for url in (self.database_url, self.message_queue, self.rate_limit_storage):
            password = urlsplit(url).password if url else None
            if password:
                values.add(password)
        return values

    @model_validator(mode="after")
    def _robots_are_reachable(self) -> "Config":
        from robot_link.addresses import parse_connect

        for address in self.robots:
            try:
                kind, _, tls = parse_connect(address)
            except ValueError as exc:
                raise ValueError(f"robots: {exc}") from None
            link = self.robot_links.get(address, RobotLinkSettings())
            if tls and not (link.fingerprint or link.ca_file or self.robot_tls_ca):
                raise ValueError(f"robots: {address} uses TLS but nothing says which certificate to trust: "
                                 f"set robot_links.\"{address}\".fingerprint (or .ca_file) or robot_tls_ca")
            if not (link.token_file or self.robot_token_file):
                raise ValueError(f"robots: {address} has no link token: set robot_token_file "
                                 f"or robot_links.\"{address}\".token_file")
        return self

    @property
    def settings_file(self) -> Path:
        return self.data_dir / SETTINGS_FILE

    @property
    def effective_database_url(self) -> str:
        return self.database_url or f"sqlite:///{self.data_dir / 'dashboard.db'}"

    @property
    def effective_packages_dir(self) -> Path:
        return self.packages_dir or self.data_dir / "packages"


def _hide_password(url: str) -> str:
    parts = urlsplit(url)
    if not parts.password:
        return url
    user = parts.username or ""
    host = parts.hostname or ""
    port = f":{parts.port}" if parts.port else ""
    return urlunsplit(parts._replace(netloc=f"{user}:***@{host}{port}"))


class ConfigError(Exception):
    """The configuration could not be read or is invalid; the message says where and why."""


def read_settings_file(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_config(data_dir: str | Path | None = None, **cli: Any) -> Config:
    """Build the configuration from all layers; ``cli`` holds only options given on the command line."""
    cli = {k: v for k, v in cli.items() if v is not None}
    if data_dir is None:
        data_dir = os.environ.get("DASHBOARD_DATA_DIR") or default_data_dir()
    data_dir = Path(data_dir).expanduser().resolve()
    file_values = read_settings_file(data_dir / SETTINGS_FILE)
    file_values.pop("data_dir", None)  # the file lives in the data dir; it cannot move it

    # here, not at load: a process handed a validated Config (gunicorn's worker) never needs it (~5 MiB)
    from pydantic_settings import BaseSettings, InitSettingsSource, SettingsConfigDict

    class _Layered(BaseSettings, Config):
        model_config = SettingsConfigDict(env_prefix="DASHBOARD_", env_nested_delimiter="__", extra="forbid")

        @classmethod
        def settings_customise_sources(cls, settings_cls, init_settings, env_settings, **_):
            return (init_settings, env_settings, InitSettingsSource(settings_cls, file_values))

    try:
        layered = _Layered(data_dir=data_dir, **cli)
    except ValidationError as exc:
        raise ConfigError(_describe(exc)) from exc
    return Config.model_construct(**dict(layered))


def _describe(exc: ValidationError) -> str:
    lines = ["invalid configuration:"]
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(root)"
        lines.append(f"  {where}: {err['msg']}")
    return "\n".join(lines)


def ensure_data_dir(config: Config) -> None:
    config.data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)


def secret_key(config: Config) -> str:
    """The session signing key: from the configuration, else a generated file readable by us only."""
    if config.secret_key:
        return config.secret_key
    path = config.data_dir / SECRET_FILE
    if not path.exists():
        ensure_data_dir(config)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(32))
    return path.read_text().strip()


def write_settings_file(path: Path, values: dict[str, Any]) -> None:
    """Atomically replace the settings file (a crash leaves the old or the new file, never half)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".settings-", suffix=".toml")
    try:
        with os.fdopen(fd, "wb") as fh:
            tomli_w.dump(values, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def update_settings_file(path: Path, section: tuple[str, ...], values: dict[str, Any] | None) -> None:
    """Set (or with ``None`` remove) one nested table of the settings file, keeping the rest."""
    data = read_settings_file(path)
    node = data
    for key in section[:-1]:
        node = node.setdefault(key, {})
    if values is None:
        node.pop(section[-1], None)
    else:
        node[section[-1]] = values
    write_settings_file(path, data)
