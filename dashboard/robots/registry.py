"""The robots this dashboard knows: one ``RobotLink`` per configured agent address, and those a
package attaches while it runs (the LTI package's per-learner simulators); and the view of them
a principal with a robot scope gets (``for_principal``)."""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING, Callable, Iterable

from .link import RobotLink
from .tls import Trust

if TYPE_CHECKING:
    from dashboard.config import Config

log = logging.getLogger("dashboard.robots")


class Robots:
    def __init__(self, links: list[RobotLink], on_change: Callable[[RobotLink], None] | None = None):
        # replaced, never changed in place: a reader iterating the list it got is never disturbed
        self.links = list(links)
        self.on_change = on_change
        self._lock = threading.RLock()
        self._started = self._stopped = False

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
            # the lab CA is the default for robots that name neither a CA nor a pinned certificate
            ca_file = settings.ca_file or (None if settings.fingerprint else config.robot_tls_ca)
            secure = kind == "tcp" and (needs_tls or settings.fingerprint or ca_file)
            trust = Trust(ca_file, settings.fingerprint, settings.server_name) if secure else None
            links.append(RobotLink(address, read(token_file), "dashboard", trust=trust, on_change=on_change))
        return cls(links, on_change)

    def start(self) -> None:
        with self._lock:
            self._started = True
            links = self.links
        for link in links:
            link.start()

    def stop(self) -> None:
        with self._lock:
            self._stopped = True
            links = self.links
        for link in links:
            link.stop()

    # -- robots attached while running ------------------------------------------------------------
    def connect(self, address: str, token: str) -> RobotLink:
        """A link to the agent at ``address`` (a package's own agent), added and, once the
        dashboard's links run, connecting. An address already linked is refused."""
        link = RobotLink(address, token, "dashboard", on_change=self.on_change)
        link.attached = True
        self.add(link)
        return link

    def add(self, link: RobotLink) -> None:
        with self._lock:
            if self._stopped:
                raise RuntimeError("the dashboard is stopping: no robot is attached now")
            if any(other.address == link.address for other in self.links):
                raise ValueError(f"robot {link.address} is linked already")
            self.links = [*self.links, link]
            if self._started:
                link.start()
        self._changed(link)

    def remove(self, link: RobotLink) -> bool:
        """Take ``link`` out and close it (its robot stops: the agent zeroes the motors when its
        link closes); False if it was not here."""
        with self._lock:
            if not any(other is link for other in self.links):
                return False
            self.links = [other for other in self.links if other is not link]
        link.stop()
        self._changed(link)
        return True

    def _changed(self, link: RobotLink) -> None:
        if self.on_change is not None:
            try:
                self.on_change(link)
            except Exception:  # telling the shells is no reason to fail attaching a robot
                log.exception("robot list change push failed")

    # -- reading ----------------------------------------------------------------------------------

    def get(self, name: str) -> RobotLink | None:
        return next((link for link in self.links if link.name == name), None)

    def statuses(self, with_pose: bool = True) -> list[dict]:
        return [link.status(with_pose) for link in self.links]

    def for_principal(self, principal) -> "Robots | ScopedRobots":
        """What ``principal`` may see: every robot, or only those of its robot scope."""
        scope = getattr(principal, "robots", None)
        return self if scope is None else ScopedRobots(self, scope)


class ScopedRobots:
    """The robots of one robot scope: the same reads as ``Robots`` (``links``, ``get``,
    ``statuses``); a robot outside the scope is not there at all (its pages and APIs answer 404)."""

    def __init__(self, robots: Robots, names: Iterable[str]):
        self._robots, self.names = robots, frozenset(names)

    @property
    def links(self) -> list[RobotLink]:
        return [link for link in self._robots.links if link.name in self.names]

    def get(self, name: str) -> RobotLink | None:
        return self._robots.get(name) if name in self.names else None

    def statuses(self, with_pose: bool = True) -> list[dict]:
        return [link.status(with_pose) for link in self.links]

    def for_principal(self, principal) -> "ScopedRobots":
        return self
