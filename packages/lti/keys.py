"""The tool's own RSA key pair, published as a JWKS (platforms check the tool's deep-linking
responses and AGS client assertions with it). One key per installation, kept in the package's
database table (store.py): every dashboard process on a shared database signs with the same
key, so a platform that fetched the JWKS from one process accepts what any process signs.

The first process to need it stores it: the key of an older installation's ``tool-key.pem``
(so a platform that knows its kid keeps working), else a new one; a process that lost the
race uses the stored one. The private key is only read to sign; the JWKS is its public part.

The key is read (or made) when it is first used, not when the dashboard starts: PyJWT and
cryptography cost ~8 MiB of a small robot's memory (issue 18), and a dashboard that no course
platform uses never needs them. Publishing the JWKS needs neither (the public JWK is stored)."""

from __future__ import annotations

import hashlib
import json
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric import rsa

KEY_FILE = "tool-key.pem"  # where an installation of before the shared key kept it (imported once)


def kid_of(public_key) -> str:
    """The key id: the first 16 hex digits of the SHA-256 of the public key's DER form (as the
    key file's kid always was: an imported key keeps its kid)."""
    from cryptography.hazmat.primitives import serialization

    der = public_key.public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return hashlib.sha256(der).hexdigest()[:16]


class ToolKey:
    def __init__(self, store, legacy_file: Path | None = None):
        """``store``: the package's Store. ``legacy_file``: an older installation's key file,
        imported if the database has no key yet."""
        self.store, self.legacy_file = store, legacy_file
        self._public: dict[str, Any] | None = None  # the stored row without its private key
        self._private_key: rsa.RSAPrivateKey | None = None
        self._lock = threading.Lock()

    @property
    def kid(self) -> str:
        return self._stored()["kid"]

    def jwks(self) -> dict:
        return {"keys": [self._stored()["public_jwk"]]}

    def sign(self, claims: dict) -> str:
        import jwt

        return jwt.encode(claims, self._signing_key(), algorithm="RS256", headers={"kid": self.kid})

    def _stored(self) -> dict[str, Any]:
        with self._lock:
            if self._public is None:
                self._public = self.store.tool_key() or self._make()
            return self._public

    def _signing_key(self) -> rsa.RSAPrivateKey:
        self._stored()
        with self._lock:
            if self._private_key is None:
                from cryptography.hazmat.primitives import serialization

                row = self.store.tool_key(private=True)
                self._private_key = serialization.load_pem_private_key(row["private_pem"].encode(), password=None)
            return self._private_key

    def _make(self) -> dict[str, Any]:
        """Store the old key file's key, or a new one, unless another process stored one first;
        the stored one."""
        import jwt
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import rsa

        if self.legacy_file is not None and self.legacy_file.exists():
            # a broken file stops here, loudly: a new key in its place would change the kid the
            # platforms know without anyone noticing
            try:
                key = serialization.load_pem_private_key(self.legacy_file.read_bytes(), password=None)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"{self.legacy_file}: not a readable private key ({exc}); "
                                 "move it away to make a new tool key") from None
            if not isinstance(key, rsa.RSAPrivateKey):
                raise ValueError(f"{self.legacy_file}: not an RSA private key; move it away to make a new tool key")
            origin = f"imported from {self.legacy_file}"
        else:
            key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
            origin = "generated"
        kid = kid_of(key.public_key())
        jwk = {**json.loads(jwt.algorithms.RSAAlgorithm.to_jwk(key.public_key())), "kid": kid,
               "alg": "RS256", "use": "sig"}
        pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption()).decode()
        stored = self.store.keep_tool_key(kid, jwk, pem, origin)
        stored.pop("private_pem")
        return stored
