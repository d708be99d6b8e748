"""Size limits of what clients send, from the environment (in MiB):

    SLAMDESK_MAX_BODY_MB       a request body other than an upload (default 16)
    SLAMDESK_MAX_UPLOAD_MB     an uploaded recording (default 20480: a long survey's bag)
    SLAMDESK_MAX_UNZIPPED_MB   what an uploaded .zip may unpack to (default 4 x the upload cap)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

MIB = 1 << 20


@dataclass(frozen=True)
class Limits:
    max_body: int
    max_upload: int
    max_unzipped: int


def _mib(name: str, default: float) -> int:
    raw = os.environ.get(name)
    try:
        value = float(raw) if raw is not None else default
    except ValueError:
        raise SystemExit(f"{name}={raw!r}: expected a number of MiB") from None
    if not value > 0:
        raise SystemExit(f"{name}={raw!r}: expected a positive number of MiB")
    return int(value * MIB)


def limits() -> Limits:
    upload = _mib("SLAMDESK_MAX_UPLOAD_MB", 20480)
    return Limits(max_body=_mib("SLAMDESK_MAX_BODY_MB", 16), max_upload=upload,
                  max_unzipped=_mib("SLAMDESK_MAX_UNZIPPED_MB", 4 * upload / MIB))
