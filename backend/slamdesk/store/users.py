"""Users, their roles, API tokens and login sessions.

Passwords are kept as argon2id hashes (argon2-cffi's defaults, RFC 9106's second choice).
Tokens and session cookies are 256 random bits; only their SHA-256 is stored, so a copy of the
database gives no way in (a fast hash is enough for a random secret; argon2 is for passwords,
which people choose)."""

from __future__ import annotations

import hashlib
import re
import secrets
from typing import cast
from datetime import datetime, timedelta, timezone

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import CursorResult, Select, delete, select
from sqlalchemy.orm import Session

from ..errors import Conflict, InputError, NotFound
from . import models as m

ROLES = ("viewer", "reviewer", "admin")  # each may do what the ones before it may
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._@-]{0,99}$")
MIN_PASSWORD = 8
_hasher = PasswordHasher()
# verified against when the name is unknown, so a wrong name costs as long as a wrong password
_DUMMY_HASH = _hasher.hash("not a password anyone has")


def role_at_least(role: str, needed: str) -> bool:
    return ROLES.index(role) >= ROLES.index(needed)


def digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def _check(name: str, role: str, password: str | None) -> None:
    if not NAME.match(name or ""):
        raise InputError("name", f"{name!r} is not a usable user name: 1-100 letters, digits, '.', '_', '@' or '-'",
                         field="name")
    if role not in ROLES:
        raise InputError("role", f"{role!r} is not a role; expected one of {', '.join(ROLES)}", field="role")
    if password is not None and len(password) < MIN_PASSWORD:
        raise InputError("password", f"must have at least {MIN_PASSWORD} characters", field="password")


def any_users(s: Session) -> bool:
    return s.scalar(select(m.User.id).limit(1)) is not None


def users_query() -> Select:
    return select(m.User).order_by(m.User.id)


def list_users(s: Session) -> list[m.User]:
    return list(s.scalars(users_query()))


def get_user(s: Session, name: str) -> m.User:
    user = s.scalar(select(m.User).where(m.User.name == name))
    if user is None:
        raise NotFound(f"no user named {name!r}")
    return user


def create_user(s: Session, name: str, role: str, password: str | None = None) -> tuple[m.User, str]:
    """A new user and their first API token (returned once; only its hash is kept)."""
    _check(name, role, password)
    if s.scalar(select(m.User.id).where(m.User.name == name)) is not None:
        raise Conflict(f"a user named {name!r} already exists")
    user = m.User(name=name, role=role, password_hash=_hasher.hash(password) if password else None)
    s.add(user)
    s.flush()
    return user, new_token(s, user, "first")


def set_password(s: Session, user: m.User, password: str) -> None:
    _check(user.name, user.role, password)
    user.password_hash = _hasher.hash(password)
    s.execute(delete(m.LoginSession).where(m.LoginSession.user_id == user.id))  # signed out everywhere


def set_role(s: Session, user: m.User, role: str) -> None:
    _check(user.name, role, None)
    user.role = role


def delete_user(s: Session, user: m.User) -> None:
    s.execute(delete(m.ApiToken).where(m.ApiToken.user_id == user.id))
    s.execute(delete(m.LoginSession).where(m.LoginSession.user_id == user.id))
    s.delete(user)


def new_token(s: Session, user: m.User, label: str = "") -> str:
    token = "sdk_" + secrets.token_urlsafe(32)
    s.add(m.ApiToken(user_id=user.id, digest=digest(token), label=label[:100]))
    return token


def revoke_tokens(s: Session, user: m.User) -> int:
    return cast(CursorResult, s.execute(delete(m.ApiToken).where(m.ApiToken.user_id == user.id))).rowcount


def user_for_token(s: Session, token: str) -> m.User | None:
    row = s.scalar(select(m.ApiToken).where(m.ApiToken.digest == digest(token)))
    if row is None:
        return None
    user = s.get(m.User, row.user_id)
    if user is None or user.disabled:
        return None
    row.last_used_at = datetime.now(timezone.utc)
    return user


def check_password(s: Session, name: str, password: str) -> m.User | None:
    """The user if the password is theirs (also rehashed if argon2's parameters changed)."""
    user = s.scalar(select(m.User).where(m.User.name == name))
    stored = user.password_hash if user is not None and not user.disabled else None
    try:
        _hasher.verify(stored or _DUMMY_HASH, password)
    except (VerificationError, InvalidHashError):
        return None
    if stored is None or user is None:
        return None
    if _hasher.check_needs_rehash(stored):
        user.password_hash = _hasher.hash(password)
    return user


def start_session(s: Session, user: m.User, hours: float) -> str:
    token = secrets.token_urlsafe(32)
    now = datetime.now(timezone.utc)
    s.execute(delete(m.LoginSession).where(m.LoginSession.expires_at < now))
    s.add(m.LoginSession(user_id=user.id, digest=digest(token), expires_at=now + timedelta(hours=hours)))
    return token


def user_for_session(s: Session, token: str) -> m.User | None:
    row = s.scalar(select(m.LoginSession).where(m.LoginSession.digest == digest(token)))
    if row is None:
        return None
    expires = row.expires_at if row.expires_at.tzinfo else row.expires_at.replace(tzinfo=timezone.utc)
    if expires < datetime.now(timezone.utc):
        return None
    user = s.get(m.User, row.user_id)
    return None if user is None or user.disabled else user


def end_session(s: Session, token: str) -> None:
    s.execute(delete(m.LoginSession).where(m.LoginSession.digest == digest(token)))
