"""What the request checks and sign-in cost: GET /api/projects through the whole app (Host and
cross-site checks, headers, the principal) in local mode, with an API token and with a session
cookie; a POST; and one argon2 password check (a sign-in). Prints one line per case.

    .venv/bin/python bench/auth_overhead.py [--requests 500]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from apitools import api_client  # noqa: E402
from slamdesk.store import Store, users  # noqa: E402


def timed(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1000


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--requests", type=int, default=500)
    n = ap.parse_args().requests
    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d))
        with api_client(store, worker=False) as c:
            c.post("/api/projects", json={"name": "p"})
            print(f"GET /api/projects, local mode (no users): {timed(lambda: c.get('/api/projects'), n):.2f} ms")
            with store.session() as s:
                _, token = users.create_user(s, "ana", "admin", "a long password")
            bearer = {"Authorization": f"Bearer {token}"}
            print(f"GET /api/projects, API token: {timed(lambda: c.get('/api/projects', headers=bearer), n):.2f} ms")
            t0 = time.perf_counter()
            c.post("/api/auth/login", json={"name": "ana", "password": "a long password"})
            print(f"POST /api/auth/login (argon2id verify): {(time.perf_counter() - t0) * 1000:.0f} ms")
            print(f"GET /api/projects, session cookie: {timed(lambda: c.get('/api/projects'), n):.2f} ms")
            k = iter(range(10**9))
            print(f"POST /api/targets-free write (project create), cookie: "
                  f"{timed(lambda: c.post('/api/projects', json={'name': f'q{next(k)}'}), n // 5):.2f} ms")
        store.close()


if __name__ == "__main__":
    main()
