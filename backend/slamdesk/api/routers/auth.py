"""Signing in and out (the dashboard's session cookie), who am I, and the users (admin)."""

from __future__ import annotations

import threading
import time

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from sqlalchemy.orm import Session

from ...store import repo
from ...store import users
from ..deps import get_session
from ..paging import Page, page
from ..schemas import LoginRequest, Me, UserCreate, UserCreated, UserOut
from ..security import SESSION_COOKIE, Principal, as_admin, principal

router = APIRouter(prefix="/api", tags=["auth"])
SESSION_HOURS = 12.0
# failed sign-ins per name: after FAIL_LIMIT in FAIL_WINDOW_S the name is locked for the window
FAIL_LIMIT, FAIL_WINDOW_S = 10, 300.0
_failures: dict[str, list[float]] = {}
_failures_lock = threading.Lock()


def _recent_failures(name: str) -> list[float]:
    now = time.monotonic()
    with _failures_lock:
        if len(_failures) > 10_000:  # names tried at random must not grow this without end
            for key in [k for k, ts in _failures.items() if not ts or now - ts[-1] >= FAIL_WINDOW_S]:
                del _failures[key]
        kept = [t for t in _failures.get(name, []) if now - t < FAIL_WINDOW_S]
        _failures[name] = kept
        return kept


@router.post("/auth/login", response_model=Me)
def login(body: LoginRequest, request: Request, response: Response, s: Session = Depends(get_session, scope="function")):
    """Check the name and password; the answer sets the session cookie (HttpOnly, SameSite=Strict,
    Secure over HTTPS) for 12 hours."""
    if len(_recent_failures(body.name)) >= FAIL_LIMIT:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, f"too many failed sign-ins for {body.name!r}; "
                            f"try again in {FAIL_WINDOW_S / 60:.0f} minutes", headers={"Retry-After": str(int(FAIL_WINDOW_S))})
    user = users.check_password(s, body.name, body.password)
    if user is None:
        with _failures_lock:
            _failures.setdefault(body.name, []).append(time.monotonic())
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong name or password")
    token = users.start_session(s, user, SESSION_HOURS)
    repo.log_event(s, user.name, "login", "user", user.id)
    response.set_cookie(SESSION_COOKIE, token, max_age=int(SESSION_HOURS * 3600), httponly=True, samesite="strict",
                        secure=request.url.scheme == "https", path="/")
    return Me(name=user.name, role=user.role, mode="session")


@router.post("/auth/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, response: Response, s: Session = Depends(get_session, scope="function")):
    token = request.cookies.get(SESSION_COOKIE)
    if token:
        users.end_session(s, token)
    response.delete_cookie(SESSION_COOKIE, path="/")


@router.get("/auth/me", response_model=Me)
def me(p: Principal = Depends(principal)):
    """Who this request is signed in as, and with which role (mode local: no users, loopback)."""
    return Me(name=p.name, role=p.role, mode=p.via)


@router.get("/users", response_model=list[UserOut])
def list_users(pg: Page = Depends(page), s: Session = Depends(get_session, scope="function"),
               _: str = Depends(as_admin)):
    return pg.of_query(s, users.users_query())


@router.post("/users", response_model=UserCreated, status_code=status.HTTP_201_CREATED)
def create_user(body: UserCreate, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_admin)):
    """A new user; the answer holds their first API token, shown only this once."""
    user, token = users.create_user(s, body.name, body.role, body.password)
    repo.log_event(s, actor, "create", "user", user.id, name=user.name, role=user.role)
    return UserCreated(name=user.name, role=user.role, token=token)


@router.delete("/users/{name}", status_code=status.HTTP_204_NO_CONTENT)
def delete_user(name: str, s: Session = Depends(get_session, scope="function"), actor: str = Depends(as_admin)):
    user = users.get_user(s, name)
    repo.log_event(s, actor, "delete", "user", user.id, name=user.name)
    users.delete_user(s, user)
