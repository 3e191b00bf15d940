"""The robots this dashboard knows: one ``RobotLink`` per configured agent address."""

from __future__ import annotations

import logging
import ssl
from pathlib import Path
from typing import Callable

from .link import RobotLink

log = logging.getLogger("dashboard.robots")


class Robots:
    def __init__(self, addresses: list[str], token: str | None, on_change: Callable[[RobotLink], None] | None = None,
                 tls_ca: Path | None = None):
        if addresses and not token:
            raise ValueError("robots are configured but no robot link token: set robot_token_file")
        tls = ssl.create_default_context(cafile=str(tls_ca)) if tls_ca else None
        self.links = [RobotLink(a, token or "", "dashboard", tls=tls if a.startswith("tcp:") else None,
                                on_change=on_change) for a in addresses]

    def start(self) -> None:
        for link in self.links:
            link.start()

    def stop(self) -> None:
        for link in self.links:
            link.stop()

    def get(self, name: str) -> RobotLink | None:
        return next((link for link in self.links if link.name == name), None)

    def statuses(self, with_pose: bool = True) -> list[dict]:
        return [link.status(with_pose) for link in self.links]


def read_token(path: Path | None) -> str | None:
    if path is None:
        return None
    from robot_link.tokens import read

    return read(path)
