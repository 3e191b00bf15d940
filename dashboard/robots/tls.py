"""Whom a robot link trusts: a pinned certificate fingerprint, a lab CA, or both.

With a pin, the chain is not checked against any CA (a robot's self-signed certificate is the
usual case); the certificate the robot shows must be exactly the pinned one. The check runs
after the TLS handshake and before the token is sent, so a wrong robot never sees the token.
"""

from __future__ import annotations

import socket
import ssl
from dataclasses import dataclass
from pathlib import Path

from robot_link.tls import fingerprint


class CertificateRefused(Exception):
    """The robot's certificate is not the one this dashboard trusts; the message says why."""


@dataclass(frozen=True)
class Trust:
    """The certificate one robot must show: signed by ``ca_file`` (for ``server_name``, default
    the host connected to), equal to ``pinned``, or both."""

    ca_file: Path | None = None
    pinned: str | None = None
    server_name: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "_context", client_context(self.ca_file, self.pinned))

    def wrap(self, sock: socket.socket, host: str, address: str) -> ssl.SSLSocket:
        """The TLS session over ``sock`` once the robot's certificate passed; else CertificateRefused."""
        try:
            tls = self._context.wrap_socket(sock, server_hostname=self.server_name or host)
        except ssl.SSLCertVerificationError as exc:
            sock.close()
            raise CertificateRefused(describe_verify_error(exc, address, self.ca_file)) from exc
        try:
            check_pin(tls, self.pinned, address)
        except CertificateRefused:
            tls.close()
            raise
        return tls


def client_context(ca_file: Path | None, pinned: str | None) -> ssl.SSLContext:
    """A TLS client context: verify against ``ca_file`` if given; with only a pin, verify nothing
    here (``check_pin`` decides)."""
    if ca_file is not None:
        return ssl.create_default_context(cafile=str(ca_file))
    if pinned is None:
        raise ValueError("a TLS robot link needs a CA file or a pinned fingerprint")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False
    context.verify_mode = ssl.CERT_NONE
    return context


def check_pin(sock: ssl.SSLSocket, pinned: str | None, address: str) -> None:
    if pinned is None:
        return
    der = sock.getpeercert(binary_form=True)
    shown = fingerprint(der) if der else "no certificate"
    if shown != pinned:
        raise CertificateRefused(f"TLS: the certificate of {address} does not match the pinned fingerprint "
                                 f"(expected {pinned}, the robot shows {shown}); refused, the token was not sent")


def describe_verify_error(exc: ssl.SSLCertVerificationError, address: str, ca_file: Path | None) -> str:
    trusted = f"the CA in {ca_file}" if ca_file else "the system's CAs"
    return f"TLS: the certificate of {address} is not trusted by {trusted}: {exc.verify_message or exc}; refused"
