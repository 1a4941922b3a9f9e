"""API tokens: random, shown once, stored as SHA-256, with scopes and an expiry.

Tokens carry 256 bits of randomness, so a plain SHA-256 (not a slow password
hash) is enough to make a leaked database useless for logging in.
"""

from __future__ import annotations

import hashlib
import secrets
from datetime import datetime, timedelta

from benchmark.server.models import Team, Token, User, utcnow
from core.errors import ConfigError

SCOPES = ("read", "submit", "download", "admin")
"""read: own submissions and quotas; submit: upload; download: processed splits;
admin: everything (granted only by the admin CLI)."""
DEFAULT_SCOPES = ("read", "submit", "download")
PREFIX = "fk_"


class AuthError(Exception):
    """A request's token is missing, unknown, expired, revoked or lacks a scope."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def parse_scopes(scopes: str | list[str] | tuple[str, ...]) -> list[str]:
    items = scopes.replace(",", " ").split() if isinstance(scopes, str) else list(scopes)
    bad = [s for s in items if s not in SCOPES]
    if bad or not items:
        raise ConfigError(f"scopes {items}: expected some of {', '.join(SCOPES)}")
    return sorted(set(items), key=SCOPES.index)


def issue_token(session, user: User, scopes=DEFAULT_SCOPES, expires_days: float | None = 90
                ) -> str:
    """Create a token for ``user`` and return it (the only time it is visible)."""
    token = PREFIX + secrets.token_urlsafe(32)
    expires = None if expires_days is None else utcnow() + timedelta(days=expires_days)
    session.add(Token(user_id=user.id, prefix=token[:10], token_hash=hash_token(token),
                      scopes=" ".join(parse_scopes(scopes)), expires_at=expires))
    session.flush()
    return token


def team_named(session, name: str) -> Team:
    """The team ``name``, created if new."""
    from sqlalchemy import select

    t = session.scalar(select(Team).where(Team.name == name))
    if t is None:
        t = Team(name=name)
        session.add(t)
        session.flush()
    return t


def create_user(session, name: str, team: str, admin: bool = False,
                scopes=DEFAULT_SCOPES, expires_days: float | None = 90) -> tuple[User, str]:
    """Create ``name`` in ``team`` (created if new) and a first token."""
    from sqlalchemy import select

    if session.scalar(select(User).where(User.name == name)) is not None:
        raise ConfigError(f"user {name!r} exists already (use admin create-token)")
    user = User(name=name, team_id=team_named(session, team).id, is_admin=admin)
    session.add(user)
    session.flush()
    scopes = parse_scopes(scopes) + (["admin"] if admin else [])
    return user, issue_token(session, user, scopes, expires_days)


def authenticate(session, header: str | None, scope: str, now: datetime | None = None
                 ) -> tuple[User, Token]:
    """The user of an ``Authorization: Bearer <token>`` header, if the token holds
    ``scope``; raises :class:`AuthError` (401 unknown / expired, 403 wrong scope)."""
    from sqlalchemy import select

    if not header or not header.lower().startswith("bearer "):
        raise AuthError(401, "missing token: send 'Authorization: Bearer <token>'")
    token = header[7:].strip()
    row = session.scalar(select(Token).where(Token.token_hash == hash_token(token)))
    if row is None or row.revoked:
        raise AuthError(401, "unknown or revoked token")
    now = now or utcnow()
    if row.expires_at is not None and row.expires_at <= now:
        raise AuthError(401, f"token {row.prefix}... expired at {row.expires_at.isoformat()}Z")
    scopes = row.scopes.split()
    if scope not in scopes and "admin" not in scopes:
        raise AuthError(403, f"token {row.prefix}... lacks the '{scope}' scope "
                        f"(it has: {', '.join(scopes)})")
    return session.get(User, row.user_id), row
