"""Issue 43 through the API: a family of claims with Holm beside the raw p values, the run
batch without results, the kept run results, and refusals worded for people."""

import numpy as np
import pytest
from conftest import episode_row

from backend import aggregate
from backend.store import Store
from trainer import stats
from trainer.presets import preset_config


@pytest.fixture
def three_methods(store: Store):
    """CRFN, concat and crfn-nofc, 3 seeds each, on the same 6 test episodes."""
    rng = np.random.default_rng(3)
    ids = {}
    for fusion, low in (("crfn", 0.5), ("concat", 0.4), ("crfn-nofc", 0.45)):
        ids[fusion] = store.create_runs(
            [preset_config("smoke", fusion=fusion, seed=s) for s in range(3)]
        )
        for run in ids[fusion]:
            values = rng.uniform(low, low + 0.3, 6)
            store.add_episodes(run, [episode_row(str(k), v, split="test") for k, v in
                                     enumerate(values)])  # fmt: skip
    return {f: ",".join(map(str, r)) for f, r in ids.items()}


def test_a_family_shows_holm_beside_each_raw_p(client, three_methods):
    a, b1, b2 = three_methods["crfn"], three_methods["concat"], three_methods["crfn-nofc"]
    r = client.get("/api/compare/family", params={"a": a, "b": f"{b1};{b2}"})
    assert r.status_code == 200, r.text
    claims = r.json()["claims"]
    single = [client.get("/api/compare", params={"a": a, "b": b}).json() for b in (b1, b2)]
    assert [c["p"] for c in claims] == pytest.approx([s["p"] for s in single])
    assert [c["p_holm"] for c in claims] == pytest.approx(stats.holm([s["p"] for s in single]))
    assert [c["p_equivalence_holm"] for c in claims] == pytest.approx(
        stats.holm([s["p_equivalence"] for s in single])
    )
    assert all(c["p_holm"] >= c["p"] for c in claims)
    assert [c["b"]["label"] for c in claims] == ["AV-Nav (concat)", "CRFN w/o fusion controller"]
    assert {c["verdict"] for c in claims} <= {"better", "worse", "equivalent", "inconclusive"}
    # One B group: a family of one, Holm changes nothing.
    one = client.get("/api/compare/family", params={"a": a, "b": b1}).json()["claims"][0]
    assert one["p_holm"] == pytest.approx(one["p"])
    # Bad groups: a 422 for the form, a 409 (in words) for runs that do not go together.
    assert client.get("/api/compare/family", params={"a": a, "b": "1,;2"}).status_code == 422
    both = client.get("/api/compare/family", params={"a": a, "b": a})
    assert both.status_code == 409 and "in both a and b" in both.json()["detail"]


def test_a_refusal_names_the_runs_of_each_value_in_words(client, store: Store):
    heard = store.create_runs([preset_config("smoke", seed=s) for s in range(2)])
    unheard = store.create_runs([preset_config("smoke", sounds="unheard", fusion="concat")])
    for run in (*heard, *unheard):
        store.add_episodes(run, [episode_row("0", 0.5, split="test")])
    r = client.get("/api/compare", params={"a": f"{heard[0]},{heard[1]}", "b": str(unheard[0])})
    detail = r.json()["detail"]
    assert r.status_code == 409 and "[" not in detail and "'" not in detail, detail
    assert f"heard (runs {heard[0]}, {heard[1]}); unheard (runs {unheard[0]})" in detail


def test_the_batch_leaves_results_out_when_asked_and_results_are_kept(client, store, three_methods):
    ids = three_methods["crfn"]
    full = client.get("/api/runs/batch", params={"ids": ids}).json()
    slim = client.get("/api/runs/batch", params={"ids": ids, "results": "false"}).json()
    assert all(r["result"] is not None for r in full["runs"])
    assert all(r["result"] is None for r in slim["runs"])
    assert [r["id"] for r in slim["runs"]] == [r["id"] for r in full["runs"]]
    assert slim["keys"] == full["keys"] and slim["labels"] == full["labels"]
    # A kept result is recomputed once the run has another episode.
    run = store.get_run(int(ids.split(",")[0]))
    before = aggregate.run_result(store, run, "test")
    assert aggregate.run_result(store, run, "test") == before
    store.add_episodes(run.id, [episode_row("new", 1.0, split="test")])
    after = aggregate.run_result(store, run, "test")
    assert after["episodes"] == before["episodes"] + 1 and after["spl"] > before["spl"]
