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
