"""Link addresses, as both sides write them: ``unix:PATH`` or ``tcp:HOST:PORT``; a dashboard
also connects to ``tls:HOST:PORT`` (TCP that must use TLS)."""

from __future__ import annotations


def parse_listen(address: str) -> tuple[str, str | tuple[str, int]]:
    """``unix:/path`` or ``tcp:HOST:PORT`` -> ("unix", path) or ("tcp", (host, port))."""
    kind, _, rest = address.partition(":")
    if kind == "unix" and rest:
        return "unix", rest
    if kind == "tcp" and (where := _host_port(rest)):
        return "tcp", where
    raise ValueError(f"listen address must be unix:PATH or tcp:HOST:PORT, not {address!r}")


def parse_connect(address: str) -> tuple[str, str | tuple[str, int], bool]:
    """What a client connects to: ``parse_listen``'s forms or ``tls:HOST:PORT`` ->
    (kind, where, TLS required)."""
    kind, _, rest = address.partition(":")
    if kind == "tls" and (where := _host_port(rest)):
        return "tcp", where, True
    if kind in ("unix", "tcp"):
        try:
            return (*parse_listen(address), False)
        except ValueError:
            pass
    raise ValueError(f"robot address must be unix:PATH, tcp:HOST:PORT or tls:HOST:PORT, not {address!r}")


def _host_port(rest: str) -> tuple[str, int] | None:
    host, _, port = rest.rpartition(":")
    if host and port.isdigit() and 0 < int(port) < 65536:
        return host.strip("[]"), int(port)
    return None
