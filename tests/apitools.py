"""Helpers of the API tests."""

from __future__ import annotations

import time


def wait_job(client, job_id: int, timeout: float = 120) -> dict:
    """Poll a job until it is done, failed or cancelled."""
    deadline = time.time() + timeout
    job = None
    while time.time() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish: {job}")


# what the dashboard sends with every request; a client on another site cannot
BROWSER_HEADERS = {"X-Requested-With": "slamdesk"}


def api_client(store, worker: bool = True, headers: dict | None = None, raise_server_exceptions: bool = True, **kw):
    """A test client of the app as the dashboard reaches it: on loopback, with the header."""
    from fastapi.testclient import TestClient

    from slamdesk.api.app import create_app

    return TestClient(create_app(store, worker=worker, **kw), base_url="http://127.0.0.1",
                      headers=BROWSER_HEADERS if headers is None else headers,
                      raise_server_exceptions=raise_server_exceptions)
