"""The robots this dashboard knows: one ``RobotLink`` per configured agent address."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Callable

from .link import RobotLink
from .tls import Trust

if TYPE_CHECKING:
    from dashboard.config import Config

log = logging.getLogger("dashboard.robots")


class Robots:
    def __init__(self, links: list[RobotLink]):
        self.links = links

    @classmethod
    def from_config(cls, config: "Config", on_change: Callable[[RobotLink], None] | None = None) -> "Robots":
        """A link per address of ``config.robots``, each with its own token and trust
        (``robot_links``, else the defaults ``robot_token_file`` and ``robot_tls_ca``)."""
        from robot_link.addresses import parse_connect
        from robot_link.tokens import read

        from dashboard.config import RobotLinkSettings

        links = []
        for address in config.robots:
            settings = config.robot_links.get(address, RobotLinkSettings())
            token_file = settings.token_file or config.robot_token_file
            if token_file is None:
                raise ValueError(f"robot {address}: no link token: set robot_token_file")
            kind, _, needs_tls = parse_connect(address)
            ca_file = settings.ca_file or config.robot_tls_ca
            secure = kind == "tcp" and (needs_tls or settings.fingerprint or ca_file)
            trust = Trust(ca_file, settings.fingerprint, settings.server_name) if secure else None
            links.append(RobotLink(address, read(token_file), "dashboard", trust=trust, on_change=on_change))
        return cls(links)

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
