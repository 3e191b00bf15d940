"""Link addresses, as both sides write them: ``unix:PATH`` or ``tcp:HOST:PORT``."""

from __future__ import annotations


def parse_listen(address: str) -> tuple[str, str | tuple[str, int]]:
    """``unix:/path`` or ``tcp:HOST:PORT`` -> ("unix", path) or ("tcp", (host, port))."""
    kind, _, rest = address.partition(":")
    if kind == "unix" and rest:
        return "unix", rest
    if kind == "tcp":
        host, _, port = rest.rpartition(":")
        if host and port.isdigit() and 0 < int(port) < 65536:
            return "tcp", (host.strip("[]"), int(port))
    raise ValueError(f"listen address must be unix:PATH or tcp:HOST:PORT, not {address!r}")
