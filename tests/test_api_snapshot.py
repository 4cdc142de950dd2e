"""The API's answers on a recorded sample: a refactoring must not change them.

The sample is ``conftest.finished_runs`` (two CRFN and two concat seeds with curves, val and
test records, a probe and a checkpoint); the answers of the read endpoints are compared with
``tests/data/api-snapshot.json``, timestamps and paths left out. A deliberate change of a
response (a new field) is recorded with
``AVNAV_UPDATE_SNAPSHOT=1 pytest tests/test_api_snapshot.py`` and shows in that file's diff.
"""

import json
import os
from pathlib import Path

from conftest import finished_runs

SNAPSHOT = Path(__file__).parent / "data" / "api-snapshot.json"
# What differs from one recording to the next: when it happened and where the database is.
VOLATILE = {"created_at", "started_at", "finished_at", "heartbeat_at", "archived_at",
            "wall_time", "database"}  # fmt: skip


def _stable(value):
    if isinstance(value, dict):
        return {k: "<volatile>" if k in VOLATILE and v is not None else _stable(v)
                for k, v in value.items()}  # fmt: skip
    if isinstance(value, list):
        return [_stable(v) for v in value]
    if isinstance(value, float):
        return round(value, 9)  # the last bits of a float sum may differ by platform
    return value


def _requests(ids: list[int]) -> list[tuple[str, dict]]:
    runs = ",".join(map(str, ids))
    crfn, concat = ",".join(map(str, ids[:2])), ",".join(map(str, ids[2:]))
    one = ids[0]
    return [
        ("/api/presets", {}),
        ("/api/fusions", {}),
        ("/api/runs", {}),
        ("/api/runs", {"fusion": "concat", "sort": "-best_val_spl"}),
        (f"/api/runs/{one}", {}),
        ("/api/runs/batch", {"ids": runs}),
        (f"/api/runs/{one}/metrics/keys", {}),
        (f"/api/runs/{one}/metrics", {"keys": "val/spl,loss", "max_points": 4}),
        (f"/api/runs/{one}/episodes", {"split": "test", "limit": 5}),
        (f"/api/runs/{one}/episodes", {"blank": "audio"}),
        (f"/api/runs/{one}/evaluations", {"split": "test"}),
        (f"/api/runs/{one}/checkpoints", {}),
        (
            "/api/episodes/compare",
            {"runs": runs, "episode_id": "1", "split": "test", "sounds": "heard"},
        ),  # fmt: skip
        ("/api/aggregate/curves", {"runs": runs, "key": "val/spl", "points": 5}),
        ("/api/aggregate/table", {"runs": runs}),
        ("/api/aggregate/table", {"runs": runs, "blank": "audio"}),
        ("/api/compare", {"a": crfn, "b": concat}),
    ]


def test_read_endpoints_answer_as_recorded(client, store):
    ids = finished_runs(store)
    answers = {}
    for path, params in _requests(ids):
        r = client.get(path, params=params)
        assert r.status_code == 200, (path, params, r.text)
        answers[f"{path}?{json.dumps(params, sort_keys=True)}"] = _stable(r.json())
    if os.environ.get("AVNAV_UPDATE_SNAPSHOT"):
        SNAPSHOT.write_text(
            json.dumps(answers, indent=1, sort_keys=True, ensure_ascii=False) + "\n"
        )
    recorded = json.loads(SNAPSHOT.read_text())
    assert recorded.keys() == answers.keys()
    for key, answer in answers.items():
        assert answer == recorded[key], key
