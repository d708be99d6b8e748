"""The dashboard's API types are the server's: frontend/openapi.json is the document the server
serves, and frontend/src/api-schema.d.ts is what openapi-typescript makes of it. A route or a schema
changed without regenerating both (scripts/openapi_types.py) fails here, before the dashboard's
calls drift from the API they call."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("openapi_types", ROOT / "scripts" / "openapi_types.py")
openapi_types = importlib.util.module_from_spec(spec)
spec.loader.exec_module(openapi_types)

REGENERATE = "out of date: run .venv/bin/python scripts/openapi_types.py and commit both files"


def test_the_committed_openapi_document_is_the_one_the_server_serves():
    assert openapi_types.DOCUMENT.read_text() == openapi_types.openapi_document(), REGENERATE


@pytest.mark.skipif(not openapi_types.GENERATOR.exists() or shutil.which("node") is None,
                    reason="openapi-typescript is installed by npm ci")
def test_the_dashboards_types_are_generated_from_that_document():
    assert openapi_types.TYPES.read_text() == openapi_types.generated_types(openapi_types.DOCUMENT), REGENERATE
