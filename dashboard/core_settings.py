"""The core package's settings: security policy an admin can change from the browser."""

from __future__ import annotations

import re

from pydantic import BaseModel, ConfigDict, Field, field_validator

_ORIGIN = re.compile(r"^https?://[A-Za-z0-9.-]+(:[0-9]{1,5})?$|^https?://\[[0-9a-fA-F:]+\](:[0-9]{1,5})?$")


class CoreSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    site_name: str = Field("robot-dashboard", min_length=1, max_length=64, title="Site name")
    embed_origins: list[str] = Field(
        default_factory=list, title="Embedding origins",
        description="Origins (scheme://host[:port]) allowed to frame embeddable pages, one per line",
    )
    reauth_minutes: float = Field(10, ge=1, le=1440, title="Re-authentication window (minutes)",
                                  description="Dangerous actions need a login at most this old")
    session_hours: float = Field(12, ge=0.1, le=720, title="Session lifetime (hours)")
    login_attempts_per_minute: int = Field(5, ge=1, le=100, title="Login attempts per minute",
                                           description="Per client address and per user name")
    api_requests_per_minute: int = Field(1800, ge=10, le=100_000, title="REST requests per minute per user",
                                         description="Over this one user's (or embed link's, or anonymous "
                                                     "address's) REST calls get 429 until the minute ends")

    @field_validator("embed_origins")
    @classmethod
    def _origins(cls, values: list[str]) -> list[str]:
        cleaned = []
        for v in values:
            v = v.strip().rstrip("/")
            if not v:
                continue
            if v == "*" or not _ORIGIN.match(v):
                raise ValueError(f"{v!r} is not an origin like https://course.example.org")
            cleaned.append(v)
        return cleaned
