"""The package manifest (``package.toml``), validated by pydantic. See docs/packages.md."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from packaging.specifiers import InvalidSpecifier, SpecifierSet

SLUG = r"^[a-z][a-z0-9_]{1,31}$"
VERB = r"^[a-z][a-z0-9_]{1,47}$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MenuEntry(_Strict):
    section: str = Field("Robot", max_length=32)
    label: str | None = Field(None, max_length=48, description="Defaults to the page title")
    order: int = 100
    icon: str | None = Field(None, pattern=r"^[a-z0-9-]{1,32}$")


class Page(_Strict):
    id: str = Field(pattern=SLUG)
    title: str = Field(max_length=64)
    template: str | None = Field(None, description="Template in the package's templates/; default <id>.html")
    permission: str = Field(description="A verb of this package, or a full '<pkg>.<verb>'")
    embeddable: bool = False
    menu: MenuEntry | None = None
    conditions: list[str] = Field(default_factory=list)


class Permission(_Strict):
    verb: str = Field(pattern=VERB)
    description: str = Field("", max_length=200)
    roles: list[str] = Field(default_factory=list, description="Roles that get it by default")
    dangerous: bool = Field(False, description="Needs a recent login")


class Manifest(_Strict):
    id: str = Field(pattern=SLUG)
    name: str = Field(max_length=64)
    version: str = Field(max_length=32)
    description: str = Field("", max_length=500)
    requires_dashboard: str = Field(">=0.1", description="PEP 440 specifier on robot-dashboard")
    hooks: str | None = Field(None, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
                              description="Python module in the package folder (default: hooks if hooks.py exists)")
    requires: list[Annotated[str, Field(pattern=SLUG)]] = Field(
        default_factory=list, description="Ids of packages this one uses; unmet, it is disabled")
    conditions: list[str] = Field(default_factory=list)
    permissions: list[Permission] = Field(default_factory=list)
    pages: list[Page] = Field(default_factory=list)

    @field_validator("requires_dashboard")
    @classmethod
    def _specifier(cls, value: str) -> str:
        try:
            SpecifierSet(value)
        except InvalidSpecifier as exc:
            raise ValueError(f"not a version specifier: {value!r}") from exc
        return value

    @model_validator(mode="after")
    def _consistent(self):
        verbs = [p.verb for p in self.permissions]
        if len(verbs) != len(set(verbs)):
            raise ValueError("permission verbs must be unique")
        pages = [p.id for p in self.pages]
        if len(pages) != len(set(pages)):
            raise ValueError("page ids must be unique")
        for page in self.pages:
            if "." not in page.permission and page.permission not in verbs:
                raise ValueError(f"page {page.id!r}: permission {page.permission!r} is not declared")
        if self.id in self.requires:
            raise ValueError("a package cannot require itself")
        return self

    def permission_name(self, verb_or_name: str) -> str:
        return verb_or_name if "." in verb_or_name else f"{self.id}.{verb_or_name}"

    def compatible_with(self, version: str) -> bool:
        return SpecifierSet(self.requires_dashboard).contains(version, prereleases=True)
