"""Runners start a service's processes somewhere and stop them again: ``local`` (process
groups on this machine) and ``docker`` (one container per instance). Both record what they
started so that a restarted dashboard finds and removes what it left behind."""

from __future__ import annotations

from typing import Protocol


class RunnerUnavailable(Exception):
    """This runner cannot be used on this machine; the message says what to install or set."""


class Runner(Protocol):
    name: str

    def launch(self, instance, index: int, argv: list[str], env: dict[str, str]) -> None:
        """Start process ``index`` of the instance (0 first); raise on failure."""

    def alive(self, instance) -> bool:
        """Whether everything the instance started still runs."""

    def stop(self, instance) -> None:
        """Stop everything the instance started (gently, then by force); idempotent."""

    def logs(self, instance, tail: int) -> str:
        """The last ``tail`` lines of the instance's output."""

    def cleanup_orphans(self) -> list[str]:
        """Stop what an earlier run of this dashboard left running; returns descriptions."""
