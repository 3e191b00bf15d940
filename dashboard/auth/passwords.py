"""Password hashing with argon2id (argon2-cffi's recommended parameters), and the password
policy of NIST SP 800-63B: a length, and a refusal of common, trivial and context-specific
passwords; no composition rules (they make passwords harder to remember, not to guess)."""

import re
from functools import lru_cache
from pathlib import Path

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

_hasher = PasswordHasher()
MIN_LENGTH = 8
MAX_LENGTH = 1024

# Verifying against this keeps the time of a login for an unknown user like that of a known one.
_DUMMY_HASH = _hasher.hash("not-a-real-password")


class PasswordPolicyError(ValueError):
    pass


BLOCKLIST_FILE = Path(__file__).with_name("common-passwords.txt")
CONTEXT_WORDS = ("robot-dashboard", "robotdashboard", "dashboard", "robot")


@lru_cache(maxsize=1)
def blocklist() -> frozenset[str]:
    lines = BLOCKLIST_FILE.read_text(encoding="utf-8").splitlines()
    return frozenset(line.strip() for line in lines if line.strip() and not line.startswith("#"))


def _is_sequence(text: str) -> bool:
    """Each character one after the previous, up or down: 12345678, abcdefgh, 87654321."""
    steps = {ord(b) - ord(a) for a, b in zip(text, text[1:])}
    return steps in ({1}, {-1})


def _is_repetition(text: str) -> bool:
    """A short piece repeated: aaaaaaaa, abcabcab, 12121212 (and eight spaces)."""
    return any(text == (text[:n] * (len(text) // n + 1))[:len(text)] for n in range(1, 4))


def check_policy(password: str, context: tuple[str, ...] = ()) -> None:
    """Raise ``PasswordPolicyError`` naming the reason; ``context`` holds words a guesser knows
    (the user name)."""
    if len(password) < MIN_LENGTH:
        raise PasswordPolicyError(f"password must have at least {MIN_LENGTH} characters")
    if len(password) > MAX_LENGTH:
        raise PasswordPolicyError(f"password must have at most {MAX_LENGTH} characters")
    folded = password.strip().lower()
    if _is_repetition(password.lower()) or _is_sequence(folded):
        raise PasswordPolicyError("password is too easy to guess: it repeats or counts characters")
    if folded in blocklist():
        raise PasswordPolicyError("password is one of the most commonly used passwords; choose another")
    # The user name or the service's name, alone or with digits and signs around it.
    core = re.sub(r"^[\W\d_]+|[\W\d_]+$", "", folded)
    words = {w.lower() for w in (*CONTEXT_WORDS, *context) if w}
    if core in words or core in blocklist():
        raise PasswordPolicyError("password is too easy to guess: it is a user or service name, or a common "
                                  "password, with digits or signs added")


def hash_password(password: str, context: tuple[str, ...] = ()) -> str:
    check_policy(password, context)
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    try:
        return _hasher.verify(password_hash or _DUMMY_HASH, password) and password_hash is not None
    except (VerificationError, InvalidHashError):
        return False
