"""Certificate fingerprints, as both sides write them: ``sha256:`` and 64 hex digits.

The agent prints the fingerprint of its certificate at start; a dashboard can pin it (a robot
with another certificate is refused before the token is sent).
"""

from __future__ import annotations

import hashlib
import ssl
from pathlib import Path

PREFIX = "sha256:"


def fingerprint(der: bytes) -> str:
    """The fingerprint of a DER-encoded certificate."""
    return PREFIX + hashlib.sha256(der).hexdigest()


def certificate_fingerprint(pem_file: Path) -> str:
    """The fingerprint of the first certificate in a PEM file."""
    return fingerprint(ssl.PEM_cert_to_DER_cert(Path(pem_file).read_text()))


def normalize(text: str) -> str:
    """``sha256:AB:CD:...`` (any case, colons optional, as openssl prints it) -> the canonical form."""
    digits = text.strip().lower()
    digits = digits[len(PREFIX):] if digits.startswith(PREFIX) else digits
    digits = digits.replace(":", "")
    if len(digits) != 64 or any(c not in "0123456789abcdef" for c in digits):
        raise ValueError(f"a certificate fingerprint is sha256: and 64 hex digits, not {text!r}")
    return PREFIX + digits
