"""The observation caches: fill on first use, count their bytes, evict least recently used."""

import numpy as np

from trainer.sim.observations import LRUTables, NodeTable


def table(calls: list) -> NodeTable:
    def compute(nodes, headings):
        calls.append((int(nodes[0]), int(headings[0])))
        return {"x": np.full((1, 10), 10 * nodes[0] + headings[0], dtype=np.float32)}

    return NodeTable(5, {"x": ((10,), np.dtype(np.float32))}, compute)


def test_views_are_computed_once_and_counted():
    calls: list = []
    t = table(calls)
    assert t.nbytes == 0
    assert t.ensure(3, 1) and not t.ensure(3, 1)
    assert t.ensure(0, 2)
    assert calls == [(3, 1), (0, 2)]
    assert t.arrays["x"][3, 1, 0] == 31 and t.arrays["x"][0, 2, 0] == 2
    assert t.nbytes == 2 * 40
    t.fill_all({"x": np.zeros((5, 4, 10), dtype=np.float32)})
    assert t.nbytes == 20 * 40 and not t.ensure(4, 3)


def test_tables_over_budget_are_evicted_oldest_first():
    cache = LRUTables(budget_bytes=3 * 40)
    tables = {}
    for key in "abc":
        tables[key] = cache.get(key, lambda: table([]))
        tables[key].ensure(0, 0)
        tables[key].ensure(1, 0)  # two views, 80 bytes each table
    cache.get("a", lambda: table([]))  # "a" is now the most recent
    cache.trim()
    assert cache.nbytes <= 3 * 40
    assert cache.get("a", lambda: table([])) is tables["a"]  # kept: most recently used
    assert cache.get("b", lambda: table([])) is not tables["b"]  # evicted, made again
