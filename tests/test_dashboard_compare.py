"""Issue 43's page side in headless Chromium: Compare that keeps its state in the URL, offers
only comparable groups, shows Holm beside raw p for a family, says when the groups differ in
more than the method, adds and removes runs and smooths by x; the run page's smoothing, its
episode panel on the test result, its baseline picker and its fit on a phone. Numbers are
checked against the API's (and the export's smoothing, backend/export.py ema).

One small database for the whole file (stored directly, no training): CRFN, concat and CRFN
w/o FC on unheard sounds (3 seeds each, the same 8 test episodes), concat and CRFN on heard
(2 seeds), and one concat run trained for more updates (a confound)."""

import json
from urllib.parse import parse_qs, urlsplit

import httpx
import numpy as np
import pytest
from conftest import episode_row
from test_dashboard import browser, serving, settle_to_phone, shot  # noqa: F401  (fixtures)

from backend.export import ema
from backend.store import Store
from trainer.presets import preset_config

pytestmark = pytest.mark.skipif(
    not __import__("test_dashboard").DIST.exists(), reason="needs the built dashboard"
)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('compare') / 'compare.db'}"
    store = Store(url)
    rng = np.random.default_rng(43)
    groups = [
        ("crfn", "unheard", 3, 0.45, {}),
        ("concat", "unheard", 3, 0.40, {}),
        ("crfn-nofc", "unheard", 3, 0.42, {}),
        ("concat", "heard", 2, 0.70, {}),
        ("crfn", "heard", 2, 0.65, {}),
        ("concat", "unheard", 1, 0.60, {"num_updates": 40}),  # the confound
    ]
    for fusion, sounds, seeds, low, extra in groups:
        configs = [
            preset_config("smoke", fusion=fusion, sounds=sounds, seed=s, **extra)
            for s in range(seeds)
        ]
        for run in store.create_runs(configs):
            # Val checks at uneven steps (every 3 updates, then one at 10): smoothing by x.
            steps = [1, 4, 7, 10] if run % 2 else [1, 4, 7, 8, 10]
            store.add_points(run, [(u, 16 * u, k, low + u / 40 + rng.uniform(0, 0.05))
                                   for u in steps for k in ("val/spl", "train/spl")])  # fmt: skip
            rows = [episode_row(str(k), rng.uniform(low, low + 0.3), split="test", draw=d,
                                sounds=sounds, checkpoint=8)
                    for k in range(8) for d in range(2)]  # fmt: skip
            # A val check whose SPL is nearly always 0: its t interval would reach below 0 %.
            rows += [episode_row(str(k), 0.9 if k == 0 else 0.0, split="val", sounds=sounds,
                                 checkpoint=4, success=float(k == 0))
                     for k in range(6)]  # fmt: skip
            store.add_episodes(run, rows)
            store.finish(run, "finished")
    store.create_runs([preset_config("smoke", fusion="concat", sounds="unheard", seed=0)])
    with serving(url) as served:
        yield served


def new_page(browser, width=1280, height=900):  # noqa: F811
    context = browser.new_context(viewport={"width": width, "height": height})
    context.set_default_timeout(90_000)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return context, page, errors


def ids_of(base: str) -> dict[tuple[str, str], list[int]]:
    """The finished runs by (fusion, sounds); the confound (40 updates) under ("confound", ...)."""
    ids = ",".join(str(i) for i in range(1, 16))
    runs = httpx.get(f"{base}/api/runs/batch", params={"ids": ids, "results": "false"}).json()
    out: dict[tuple[str, str], list[int]] = {}
    for r in runs["runs"]:
        if r["status"] == "finished":
            fusion = "confound" if r["config"]["num_updates"] == 40 else r["fusion"]
            out.setdefault((fusion, r["sounds"]), []).append(r["id"])
    return out


def sticking_out(page) -> list[str]:
    """The elements past a 390 px screen that no scrolling box holds (what widens the page)."""
    return page.evaluate("""[...document.querySelectorAll('body *')]
        .filter(e => e.getBoundingClientRect().right > 391)
        .filter(e => { for (let p = e.parentElement; p; p = p.parentElement)
            if (['auto', 'scroll', 'hidden'].includes(getComputedStyle(p).overflowX)) return false;
            return true; })
        .map(e => `${e.tagName}.${e.className}#${e.id} ${e.getBoundingClientRect().right}`)
        .slice(0, 12)""")


def hash_params(page) -> dict[str, str]:
    query = urlsplit(page.evaluate("location.hash").removeprefix("#")).query
    return {k: v[0] for k, v in parse_qs(query).items()}


def test_compare_opens_on_claims_with_holm_and_keeps_its_state_in_the_url(base, browser):  # noqa: F811
    groups = ids_of(base)
    every = ",".join(str(i) for k, ids in sorted(groups.items()) if k[0] != "confound" for i in ids)
    context, page, errors = new_page(browser)
    # The study note's link form: the registered claims, resolved to groups by fusion.
    page.goto(f"{base}/#/compare?runs={every}&key=val/spl&mode=groups"
              "&claims=crfn:concat,crfn:crfn-nofc&sounds=unheard")  # fmt: skip
    page.wait_for_selector("#family-table tbody tr")
    state = hash_params(page)
    assert state["a"] == "CRFN (β=0.2)|unheard" and state["b"] == "AV-Nav (concat)|unheard"
    assert state["vs"] == "CRFN w/o fusion controller|unheard" and "claims" not in state
    # The page's p values are the API's, raw beside Holm.
    crfn, concat, nofc = (groups[(f, "unheard")] for f in ("crfn", "concat", "crfn-nofc"))
    join = lambda ids: ",".join(map(str, ids))  # noqa: E731
    asked = {"a": join(crfn), "b": f"{join(concat)};{join(nofc)}"}
    family = httpx.get(f"{base}/api/compare/family", params=asked).json()
    rows = page.locator("#family-table tbody tr")
    assert rows.count() == 2
    for i, claim in enumerate(family["claims"]):
        raw = rows.nth(i).locator("[data-p=raw]").inner_text()
        holm = rows.nth(i).locator("[data-p=holm]").inner_text()
        assert (raw, holm) == (f"{claim['p']:.2g}", f"{claim['p_holm']:.2g}"), (raw, holm)
    assert "unadjusted: one claim" in page.locator("#paired-verdict").inner_text()
    holm_line = page.locator("#paired-holm").inner_text()
    assert f"p = {family['claims'][0]['p_holm']:.2g}" in holm_line
    # Only comparable groups are offered as B: the heard ones are greyed, with the reason.
    heard = page.locator("#paired-b option", has_text="heard (2 runs)")
    assert heard.count() == 2
    for i in range(2):
        assert heard.nth(i).is_disabled()
        assert "not comparable (sounds heard vs unheard)" in heard.nth(i).inner_text()
    assert not page.locator("#paired-b option", has_text="CRFN w/o").is_disabled()
    # Only the method differs between CRFN and concat here: no warning.
    assert page.locator("#config-diff").get_attribute("data-fields") == "fusion"
    assert page.locator("#config-warning").count() == 0
    # Every choice goes into the URL and comes back on reload.
    page.select_option("#paired-metric", "sr")
    page.fill("#paired-margin", "3")
    page.locator("#paired-margin").dispatch_event("change")
    page.select_option("#compare-mode", "runs")
    page.select_option("#compare-axis", "env_steps")
    page.locator("#smoothing").fill("0.6")
    page.locator("#compare-split").select_option("val")
    state = hash_params(page)
    assert (state["metric"], state["margin"]) == ("sr", "3") and "mode" not in state  # default
    assert (state["axis"], state["smooth"], state["split"]) == ("env_steps", "0.60", "val")
    shot(page, "compare-family")
    page.reload()
    page.wait_for_selector("#paired-verdict, #paired-refusal")
    assert page.locator("#paired-metric").input_value() == "sr"
    assert page.locator("#paired-margin").input_value() == "3"
    assert page.locator("#compare-mode").input_value() == "runs"
    assert page.locator("#compare-split").input_value() == "val"
    assert page.locator("#smoothing").input_value() == "0.6"
    assert page.locator("#paired-a").input_value() == "CRFN (β=0.2)|unheard"
    assert page.locator("#paired-family-choice input:checked").count() == 1
    # Per-run curves are each run's measured points, smoothed by x as the export smooths.
    page.wait_for_function("JSON.parse(document.querySelector('#compare-chart')"
                           ".dataset.series || '{}').x?.length > 0")  # fmt: skip
    drawn = json.loads(page.locator("#compare-chart").get_attribute("data-series"))
    run = crfn[0]
    label = next(k for k in drawn["lines"] if k.endswith(f"#{run}"))
    asked = {"keys": "val/spl", "axis": "env_steps"}
    series = httpx.get(f"{base}/api/runs/{run}/metrics", params=asked).json()["series"][0]
    mine = [(x, y) for x, y in zip(drawn["x"], drawn["lines"][label], strict=True) if y is not None]
    assert [x for x, _ in mine] == series["x"]
    assert [y for _, y in mine] == pytest.approx(ema(series["y"], 0.6, series["x"]))
    # On a phone the page keeps to the screen (wide tables scroll in their own box).
    page.set_viewport_size({"width": 390, "height": 844})
    settle_to_phone(page)
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 390, (width, sticking_out(page))
    shot(page, "compare-family-phone")
    context.close()
    assert not errors, errors


def test_compare_warns_of_confounds_adds_and_removes_runs_and_groups_at_measured_steps(
    base,
    browser,  # noqa: F811
):
    groups = ids_of(base)
    crfn = groups[("crfn", "unheard")]
    confound = groups[("confound", "unheard")]
    shown = crfn + confound
    context, page, errors = new_page(browser)
    page.goto(f"{base}/#/compare?runs={','.join(map(str, shown))}&mode=groups&smooth=0.5")
    page.wait_for_selector("#config-warning")
    fields = page.locator("#config-diff").get_attribute("data-fields").split(",")
    assert fields[0] == "fusion" and "num_updates" in fields
    warning = page.locator("#config-warning").inner_text()
    assert "besides fusion" in warning and "num_updates (" in warning
    # Grouped curves: only the steps the group's runs measured, smoothed by x.
    page.wait_for_function("JSON.parse(document.querySelector('#compare-chart')"
                           ".dataset.series || '{}').x?.length > 0")  # fmt: skip
    drawn = json.loads(page.locator("#compare-chart").get_attribute("data-series"))
    curves = httpx.get(f"{base}/api/aggregate/curves", params={
        "runs": ",".join(map(str, crfn)), "key": "val/spl", "grid": "measured"}).json()  # fmt: skip
    group = curves["groups"][0]
    assert group["x"] == [1, 4, 7, 8, 10]  # the union of the runs' val steps, nothing between
    line = next(v for k, v in drawn["lines"].items() if k.startswith("CRFN") and "(n=" in k)
    mine = [y for x, y in zip(drawn["x"], line, strict=True) if x in group["x"]]
    assert mine == pytest.approx(ema(group["mean"], 0.5, group["x"]))
    # Remove the confound, then add a concat run back by id: a new page with those runs.
    page.locator(f".chip-remove[data-run='{confound[0]}']").click()
    page.wait_for_function(f"!location.hash.includes(',{confound[0]}')")
    page.wait_for_selector("#results tbody tr")
    assert hash_params(page)["runs"] == ",".join(map(str, crfn))
    page.fill("#add-runs", "x1")
    page.locator(".add-runs button").click()
    assert "not a run id: x1" in page.locator("#add-runs-error").inner_text()
    concat = groups[("concat", "unheard")][0]
    page.fill("#add-runs", f"#{concat}")
    page.locator(".add-runs button").click()
    page.wait_for_function(f"location.hash.includes(',{concat}')")
    page.wait_for_selector("#paired-verdict")
    assert page.locator(".run-chips .chip").count() == len(crfn) + 1
    assert page.locator("#config-warning").count() == 0
    shot(page, "compare-confound-removed")
    context.close()
    assert not errors, errors


def test_the_run_page_smooths_opens_on_its_result_and_fits_a_phone(base, browser):  # noqa: F811
    groups = ids_of(base)
    run = groups[("crfn", "unheard")][1]  # seed 1
    context, page, errors = new_page(browser, width=390, height=844)
    page.goto(f"{base}/#/run/{run}")
    # The episode panel opens on the result: the test episodes of the best val checkpoint.
    page.wait_for_selector("#episodes tbody tr[data-episode-id]")
    assert page.locator(".episode-filter-split").input_value() == "test"
    assert page.locator(".episode-filter-blank").input_value() == "none"
    assert "· test ·" in page.locator("#episodes .group-row").first.inner_text()
    # Val intervals of a proportion stay in [0, 100] (clipped, as the note says).
    page.wait_for_selector("#val-table tbody tr")
    evaluations = httpx.get(f"{base}/api/runs/{run}/evaluations", params={"split": "val"}).json()
    assert evaluations[0]["spl_low"] == 0.0  # the raw t interval reached below 0: clipped
    cell = page.locator("#val-table td[data-metric=spl]").first.inner_text()
    assert cell == f"{evaluations[0]['spl']:.1f} [0.0, {evaluations[0]['spl_high']:.1f}]"
    assert "clipped to [0, 100]" in page.locator("#val-note").inner_text()
    # The baseline picker: finished runs of the same dataset and sounds, the same seed first.
    page.locator("#episodes tbody tr[data-episode-id]").first.click()
    page.wait_for_selector("#baseline option[value]:not([value=''])", state="attached")
    offered = [int(v) for v in page.locator("#baseline option").evaluate_all(
        "os => os.map(o => o.value).filter(Boolean)")]  # fmt: skip
    runs = {
        r["id"]: r for r in httpx.get(f"{base}/api/runs", params={"limit": 200}).json()["items"]
    }
    me = runs[run]
    queued = [i for i, r in runs.items() if r["status"] == "queued"]
    assert offered and run not in offered and queued and not set(queued) & set(offered)
    assert all(runs[i]["status"] == "finished" and runs[i]["sounds"] == me["sounds"]
               and runs[i]["dataset"] == me["dataset"] for i in offered)  # fmt: skip
    seeds = [runs[i]["seed"] for i in offered]
    same = seeds.count(me["seed"])
    assert same and seeds[:same] == [me["seed"]] * same
    assert runs[offered[0]]["fusion"] == "concat"  # the same-seed baseline on top
    page.select_option("#baseline", str(offered[0]))
    settle_to_phone(page)
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 390, (width, sticking_out(page))
    shot(page, "run-phone-baseline")
    # Smoothing: the same EMA by x as Compare's and the export's, on the drawn line.
    page.locator("#run-smoothing").fill("0.7")
    key = "train-spl"
    page.wait_for_selector(f"#chart-{key}[data-series]", state="attached")
    drawn = json.loads(page.locator(f"#chart-{key}").get_attribute("data-series"))
    series = httpx.get(f"{base}/api/runs/{run}/metrics", params={"keys": "train/spl"}).json()
    s = series["series"][0]
    assert drawn["x"] == s["x"] and drawn["y"] == pytest.approx(ema(s["y"], 0.7, s["x"]))
    context.close()
    # ... and the same page on a desktop (its screenshot).
    context, page, errors2 = new_page(browser)
    page.goto(f"{base}/#/run/{run}")
    page.wait_for_selector("#episodes tbody tr[data-episode-id]")
    shot(page, "run-desktop")
    context.close()
    assert not errors + errors2, errors + errors2
