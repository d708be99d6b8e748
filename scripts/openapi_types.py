"""Write the API's OpenAPI document (frontend/openapi.json) and the dashboard's types generated
from it (frontend/src/api-schema.d.ts, by openapi-typescript). Run after changing a route or a
schema: tests/test_api_types.py fails while either file is out of date.

    .venv/bin/python scripts/openapi_types.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCUMENT = ROOT / "frontend" / "openapi.json"
TYPES = ROOT / "frontend" / "src" / "api-schema.d.ts"
GENERATOR = ROOT / "node_modules" / ".bin" / "openapi-typescript"


def openapi_document() -> str:
    """The document as the server serves it at /openapi.json, in a stable text form."""
    sys.path.insert(0, str(ROOT / "backend"))
    from slamdesk.api.app import create_app
    from slamdesk.store import Store

    with tempfile.TemporaryDirectory() as tmp:
        doc = create_app(Store(Path(tmp) / "data"), worker=False).openapi()
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def generated_types(document: Path) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "api-schema.d.ts"
        # request fields with a default are optional; tuples keep their length
        subprocess.run([str(GENERATOR), str(document), "-o", str(out), "--default-non-nullable", "false"], check=True, capture_output=True)
        return out.read_text()


def main() -> None:
    DOCUMENT.write_text(openapi_document())
    TYPES.write_text(generated_types(DOCUMENT))
    print(f"wrote {DOCUMENT.relative_to(ROOT)} and {TYPES.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
