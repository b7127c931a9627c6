"""Password hashing (argon2id) and opaque tokens stored only as keyed SHA-256 hashes."""

from __future__ import annotations

import functools
import hashlib
import hmac
import secrets

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from forceskill.services.accounts.common_passwords import COMMON_PASSWORDS

_hasher = PasswordHasher()
TOKEN_PREFIX = "fsk_"


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


@functools.cache
def _dummy_hash() -> str:
    return _hasher.hash(secrets.token_urlsafe(16))


def verify_against_dummy(password: str) -> None:
    """Spend a real argon2 verification when there is no account to check (unknown or inactive
    email), so that the answer takes as long as for a wrong password."""
    verify_password(_dummy_hash(), password)


MIN_PASSWORD_LENGTH = 12


def password_problem(password: str, *context: str) -> str | None:
    """Why `password` is refused as a new password (NIST SP 800-63B), or None.

    At least 12 characters; not a very common password; not built from the account's own
    email or name, nor the service's name.
    """
    if len(password) < MIN_PASSWORD_LENGTH:
        return f"the password needs at least {MIN_PASSWORD_LENGTH} characters"
    folded = password.casefold()
    if folded in COMMON_PASSWORDS or len(set(folded)) < 3:
        return "this password is among the most common ones; choose another"
    words = {"forceskill", *(c.casefold() for c in context if len(c) >= 4)}
    if any(folded.replace(" ", "") in {w, w + "123", w + "1234"} for w in words):
        return "the password must not be your email, your name or the service's name"
    return None


def new_token() -> str:
    """A fresh bearer or session token; shown to its owner once, never stored."""
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def token_digest(secret_key: str, token: str) -> str:
    """Keyed hash of a token: a stolen database alone cannot be used to forge lookups."""
    return hmac.new(secret_key.encode(), token.encode(), hashlib.sha256).hexdigest()


def new_password() -> str:
    return secrets.token_urlsafe(12)
