"""The dashboard's API types are generated from the API's OpenAPI document, not kept by hand."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FRONTEND = ROOT / "frontend"


def test_the_dashboard_s_api_types_match_the_openapi_document(tmp_path):
    document = tmp_path / "openapi.json"
    with document.open("w") as out:
        subprocess.run([sys.executable, "scripts/openapi.py"], cwd=ROOT, stdout=out, check=True)
    tool = FRONTEND / "node_modules" / ".bin" / "openapi-typescript"
    assert tool.exists(), "frontend/node_modules is missing: `make test` installs it"
    generated = tmp_path / "api-schema.ts"
    subprocess.run([str(tool), str(document), "-o", str(generated)], cwd=FRONTEND, check=True)
    committed = (FRONTEND / "src" / "api-schema.ts").read_text()
    assert generated.read_text() == committed, (
        "frontend/src/api-schema.ts is stale: a response model changed; run `make types`"
    )
    # The episode and run records the dashboard reads come from it, not a copy in types.ts.
    types = (FRONTEND / "src" / "types.ts").read_text()
    for name in ("RunListItem", "RunDetail", "EpisodeOut", "Metrics", "FloorPlanOut", "HealthOut"):
        assert f'Schemas["{name}"]' in types, name
