"""Print the API's OpenAPI document (JSON, keys sorted), as ``GET /openapi.json`` serves it.

    python scripts/openapi.py > openapi.json

The dashboard's TypeScript types (frontend/src/api-schema.ts) are generated from it by
openapi-typescript (``make types``); tests/test_api_types.py fails when they are stale.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def openapi_document() -> dict:
    with tempfile.TemporaryDirectory() as folder:  # the app opens a database: a throwaway one
        os.environ.update(
            AVNAV_DATABASE_URL=f"sqlite:///{folder}/openapi.db",
            AVNAV_RUNS=f"{folder}/runs",
            AVNAV_VIEWER_PORT="off",
        )
        from backend.api.app import create_app
        from backend.settings import load_settings

        app = create_app(load_settings())
        document = app.openapi()
        app.state.store.engine.dispose()
        return document


if __name__ == "__main__":
    print(json.dumps(openapi_document(), indent=1, sort_keys=True))
