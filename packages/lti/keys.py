"""The tool's own RSA key pair: generated once into the package's data folder, published as a
JWKS (platforms check the tool's deep-linking responses and AGS client assertions with it).

The key is read (or generated) when it is first used, not when the dashboard starts: PyJWT and
cryptography cost ~8 MiB of a small robot's memory (issue 18), and a dashboard that no course
platform uses never needs them."""

from __future__ import annotations

import hashlib
import json
import os
import threading
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric import rsa

KEY_FILE = "tool-key.pem"


class ToolKey:
    def __init__(self, path: Path):
        self.path = path
        self._private_key: rsa.RSAPrivateKey | None = None
        self._kid: str | None = None
        self._lock = threading.Lock()

    @classmethod
    def load_or_create(cls, folder: Path) -> "ToolKey":
        """The key of ``folder``: read from its file, or generated into it, on first use."""
        return cls(folder / KEY_FILE)

    @property
    def private_key(self) -> rsa.RSAPrivateKey:
        self._load()
        return self._private_key

    @property
    def kid(self) -> str:
        self._load()
        return self._kid

    def _load(self) -> None:
        with self._lock:
            if self._private_key is not None:
                return
            from cryptography.hazmat.primitives import serialization
            from cryptography.hazmat.primitives.asymmetric import rsa

            if not self.path.exists():
                key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
                pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                        serialization.NoEncryption())
                tmp = self.path.with_suffix(".tmp")
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
                with os.fdopen(fd, "wb") as f:
                    f.write(pem)
                os.replace(tmp, self.path)  # two processes starting at once keep one key
            private_key = serialization.load_pem_private_key(self.path.read_bytes(), password=None)
            public = private_key.public_key().public_bytes(serialization.Encoding.DER,
                                                           serialization.PublicFormat.SubjectPublicKeyInfo)
            self._kid = hashlib.sha256(public).hexdigest()[:16]
            self._private_key = private_key

    def jwks(self) -> dict:
        import jwt

        jwk = json.loads(jwt.algorithms.RSAAlgorithm.to_jwk(self.private_key.public_key()))
        return {"keys": [{**jwk, "kid": self.kid, "alg": "RS256", "use": "sig"}]}

    def sign(self, claims: dict) -> str:
        import jwt

        return jwt.encode(claims, self.private_key, algorithm="RS256", headers={"kid": self.kid})
