"""User accounts, password hashing and login tokens (tables of migrations/0002_accounts.sql).

Passwords are hashed with argon2id (argon2-cffi); tokens are random 256-bit strings of which
only the SHA-256 digest is stored, so a leaked database file does not open a session. A token
is either a browser session cookie or a bearer token for REST clients; both expire after
`ttl_s` seconds. Roles: "clinician" (patients and sessions) and "admin" (also user accounts).
The server layer maps the typed errors below to HTTP; this module is the only place touching
the account tables.
"""

from __future__ import annotations

import hashlib
import logging
import re
import secrets
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Final, Literal, Protocol

import sqlite_utils
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from app.errors import AuthError, ConflictError, InvalidInputError, NotFoundError

ROLES: Final[tuple[str, str]] = ("clinician", "admin")
Role = Literal["clinician", "admin"]
TokenKind = Literal["cookie", "bearer"]
MIN_PASSWORD_LEN: Final[int] = 10
_USERNAME = re.compile(r"^[A-Za-z0-9_.@-]{2,64}$")
log = logging.getLogger("kneetune.accounts")


class _StoreLike(Protocol):
    def connection(self) -> sqlite_utils.Database: ...

    def transaction(self) -> AbstractContextManager[sqlite_utils.Database]: ...


@dataclass(frozen=True, slots=True)
class User:
    """An account as the rest of the program sees it (never the password hash)."""

    id: int
    username: str
    role: Role
    display_name: str
    active: bool
    created_at: float  # Unix s

    @property
    def is_admin(self) -> bool:
        return self.role == "admin"

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "username": self.username,
            "role": self.role,
            "display_name": self.display_name,
            "active": self.active,
            "created_at": self.created_at,
        }


def _row_user(row: dict[str, Any]) -> User:
    return User(
        id=int(row["id"]),
        username=str(row["username"]),
        role=row["role"],
        display_name=str(row["display_name"]),
        active=bool(row["active"]),
        created_at=float(row["created_at"]),
    )


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def token_digest(token: str) -> str:
    """The stored (SHA-256 hex) form of a login token: what revocation listeners receive."""
    return _digest(token)


COMMON_PASSWORDS_FILE = Path(__file__).with_name("common_passwords.txt")
"""Common passwords refused at any length (the file names its source)."""


@cache
def common_passwords() -> frozenset[str]:
    """The shipped list of common passwords, lower-cased."""
    lines = COMMON_PASSWORDS_FILE.read_text(encoding="utf-8").splitlines()
    return frozenset(ln.strip() for ln in lines if ln.strip() and not ln.startswith("#"))


def validate_username(username: str) -> str:
    """Return the username if it is 2..64 characters of letters, digits and _ . @ -."""
    if not isinstance(username, str) or not _USERNAME.match(username):
        raise InvalidInputError(
            f"invalid username {username!r}",
            field="username",
            fix="use 2 to 64 characters: letters, digits, '_', '.', '@' or '-'",
        )
    return username


def validate_password(password: str) -> str:
    """Return the password if it has MIN_PASSWORD_LEN to 256 characters and is not one of the
    common passwords (common_passwords(), compared case-insensitively; the API schema says
    the same)."""
    if not isinstance(password, str) or len(password) < MIN_PASSWORD_LEN or len(password) > 256:
        raise InvalidInputError(
            "password too short or too long",
            field="password",
            fix=f"use {MIN_PASSWORD_LEN} to 256 characters",
        )
    if password.lower() in common_passwords():
        raise InvalidInputError(
            "this password is one of the most common ones and is guessed first",
            field="password",
            fix="choose a less common password, e.g. several unrelated words",
        )
    return password


def validate_role(role: str) -> Role:
    if role not in ROLES:
        raise InvalidInputError(
            f"unknown role {role!r}", field="role", fix=f"use one of {', '.join(ROLES)}"
        )
    return role  # type: ignore[return-value]


class Accounts:
    """Account and token operations on the store's SQLite database.

    Args:
        store: app.storage.store.Store (connection() and transaction()), with
            migration 0002 applied.
        ttl_s: lifetime of a login token in s.
        hasher: argon2 hasher; the default uses argon2-cffi's recommended parameters (tests
            pass cheaper ones; a login made with other parameters is re-hashed).
        concurrency: at most this many hashes or verifications run at once (each holds
            about 64 MiB and a core for tens of ms); callers beyond it wait.
    """

    def __init__(
        self,
        store: _StoreLike,
        ttl_s: float = 12 * 3600.0,
        hasher: PasswordHasher | None = None,
        concurrency: int = 2,
    ) -> None:
        self._store = store
        self.ttl_s = ttl_s
        self._hasher = hasher or PasswordHasher()
        self._slots = threading.BoundedSemaphore(max(1, concurrency))
        self._dummy_hash = self._hash(secrets.token_hex(16))
        self.revoke_listeners: list[Callable[[str | None, int | None], None]] = []
        """Called with (token digest, None) when one token is revoked and (None, user id)
        when all of a user's are (password change, deactivation); must not block."""

    def _hash(self, password: str) -> str:
        with self._slots:
            return self._hasher.hash(password)

    def _verify(self, pw_hash: str, password: str) -> None:
        with self._slots:
            self._hasher.verify(pw_hash, password)

    def _revoked(self, digest: str | None, user_id: int | None) -> None:
        for listener in list(self.revoke_listeners):
            try:
                listener(digest, user_id)
            except Exception:  # a listener's failure must not undo the revocation
                log.exception("revocation listener failed")

    @property
    def _db(self) -> sqlite_utils.Database:
        return self._store.connection()

    def count(self) -> int:
        return int(self._db.execute("SELECT count(*) FROM users").fetchone()[0])

    def create_user(
        self, username: str, password: str, role: str = "clinician", display_name: str = ""
    ) -> User:
        """Create an account; raises ConflictError when the username is taken."""
        validate_username(username)
        validate_password(password)
        role = validate_role(role)
        pw_hash = self._hash(password)
        with self._store.transaction() as db:
            if db.execute("SELECT 1 FROM users WHERE username = ?", [username]).fetchone():
                raise ConflictError(
                    f"user {username!r} already exists",
                    field="username",
                    fix="choose another username or update the existing account",
                )
            cur = db.execute(
                "INSERT INTO users (username, password_hash, role, display_name, active, "
                "created_at) VALUES (?, ?, ?, ?, 1, ?)",
                [username, pw_hash, role, display_name[:200], time.time()],
            )
        return self.get(int(cur.lastrowid or 0))

    def get(self, user_id: int) -> User:
        row = self._db.execute(
            "SELECT id, username, role, display_name, active, created_at FROM users WHERE id = ?",
            [user_id],
        ).fetchone()
        if row is None:
            raise NotFoundError(
                f"no user with id {user_id}", field="user_id", fix="list users to find the id"
            )
        return _row_user(
            dict(
                zip(
                    ("id", "username", "role", "display_name", "active", "created_at"),
                    row,
                    strict=True,
                )
            )
        )

    def find(self, username: str) -> User | None:
        row = self._db.execute("SELECT id FROM users WHERE username = ?", [username]).fetchone()
        return None if row is None else self.get(int(row[0]))

    def list_users(self) -> list[User]:
        """Every account, by id; a row that cannot be read is skipped and logged."""
        ids = [int(r[0]) for r in self._db.execute("SELECT id FROM users ORDER BY id")]
        out = []
        for i in ids:
            try:
                out.append(self.get(i))
            except (ValueError, TypeError) as e:
                log.error("skipped unreadable user row %d: %s", i, e)
        return out

    def update_user(
        self,
        user_id: int,
        *,
        role: str | None = None,
        password: str | None = None,
        display_name: str | None = None,
        active: bool | None = None,
        actor_id: int | None = None,
    ) -> User:
        """Change role, password, display name or active flag; a password change or a
        deactivation revokes the user's tokens. actor_id, the admin making the change, may
        not demote or deactivate their own account (another admin can)."""
        self.get(user_id)
        sets: dict[str, Any] = {}
        if role is not None:
            sets["role"] = validate_role(role)
        if password is not None:
            sets["password_hash"] = self._hash(validate_password(password))
        if display_name is not None:
            sets["display_name"] = display_name[:200]
        if active is not None:
            sets["active"] = 1 if active else 0
        if not sets:
            return self.get(user_id)
        with self._store.transaction() as db:
            self._guard_last_admin(db, user_id, sets)
            if actor_id == user_id and _demotes(sets):
                raise ConflictError(
                    "you cannot demote or deactivate your own account here: it would end "
                    "your own access to account management",
                    field="role" if "role" in sets else "active",
                    fix="ask another admin to change this account",
                )
            cols = ", ".join(f"{k} = ?" for k in sets)
            db.execute(f"UPDATE users SET {cols} WHERE id = ?", [*sets.values(), user_id])
            if password is not None or active is False:
                db.execute("DELETE FROM auth_tokens WHERE user_id = ?", [user_id])
        if password is not None or active is False:
            self._revoked(None, user_id)
        return self.get(user_id)

    def _guard_last_admin(self, db: Any, user_id: int, sets: dict[str, Any]) -> None:
        """Refuse (inside the caller's transaction) to demote or deactivate the last active
        admin: without one, only the command line could manage accounts again."""
        if not _demotes(sets):
            return
        row = db.execute("SELECT role, active FROM users WHERE id = ?", [user_id]).fetchone()
        if row is None or row[0] != "admin" or not row[1]:
            return
        others = db.execute(
            "SELECT count(*) FROM users WHERE role = 'admin' AND active = 1 AND id != ?",
            [user_id],
        ).fetchone()[0]
        if not others:
            raise ConflictError(
                "this is the last active admin: demoting or deactivating it would leave "
                "nobody able to manage accounts",
                field="role" if "role" in sets else "active",
                fix="make another user an admin first",
            )

    def authenticate(self, username: str, password: str) -> User:
        """Return the user when the password matches; AuthError otherwise (same message for
        an unknown user and a wrong password, and the same argon2 work, so neither leaks)."""
        row = self._db.execute(
            "SELECT id, password_hash, active FROM users WHERE username = ?", [username]
        ).fetchone()
        pw_hash = row[1] if row else self._dummy_hash
        try:
            self._verify(pw_hash, password)
            ok = row is not None and bool(row[2])
        except (VerificationError, InvalidHashError):
            ok = False
        if not ok or row is None:
            raise AuthError(
                "wrong username or password", field="password", fix="check both and try again"
            )
        if self._hasher.check_needs_rehash(pw_hash):
            with self._store.transaction() as db:
                db.execute(
                    "UPDATE users SET password_hash = ? WHERE id = ?",
                    [self._hash(password), row[0]],
                )
        return self.get(int(row[0]))

    def issue_token(self, user: User, kind: TokenKind = "bearer") -> tuple[str, float]:
        """Create a login token; returns (token, expiry as Unix s). Only its digest is kept."""
        token = secrets.token_urlsafe(32)
        now = time.time()
        expires = now + self.ttl_s
        with self._store.transaction() as db:
            db.execute("DELETE FROM auth_tokens WHERE expires_at_s < ?", [now])
            db.execute(
                "INSERT INTO auth_tokens (token_sha256, user_id, kind, created_at, expires_at_s) "
                "VALUES (?, ?, ?, ?, ?)",
                [_digest(token), user.id, kind, time.time(), expires],
            )
        return token, expires

    def resolve_token(self, token: str) -> User | None:
        """The active user owning an unexpired token, or None."""
        if not token or len(token) > 200:
            return None
        row = self._db.execute(
            "SELECT user_id, expires_at_s FROM auth_tokens WHERE token_sha256 = ?",
            [_digest(token)],
        ).fetchone()
        if row is None or float(row[1]) < time.time():
            return None
        user = self.get(int(row[0]))
        return user if user.active else None

    def revoke_token(self, token: str) -> None:
        with self._store.transaction() as db:
            db.execute("DELETE FROM auth_tokens WHERE token_sha256 = ?", [_digest(token)])
        self._revoked(_digest(token), None)

    def ensure_admin(self, username: str = "admin") -> str | None:
        """On first run (no users at all) create an admin with a random password and return
        that password so the caller can print it once; return None when users exist."""
        if self.count() > 0:
            return None
        password = secrets.token_urlsafe(12)
        self.create_user(username, password, role="admin", display_name="Administrator")
        return password

    def set_admin(self, username: str, password: str) -> User:
        """Create the admin account, or reset its password and role when it exists."""
        existing = self.find(validate_username(username))
        if existing is None:
            return self.create_user(username, password, role="admin")
        return self.update_user(existing.id, role="admin", password=password, active=True)


def _demotes(sets: dict[str, Any]) -> bool:
    """The update takes the admin role away or deactivates the account."""
    return bool(sets.get("role", "admin") != "admin" or sets.get("active", 1) == 0)
