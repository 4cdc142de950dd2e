"""The sweep page in real headless Chromium against a live ``avnav serve``: a beta_init sweep
(3 values x 2 seeds, finished runs stored directly) draws and lists the API's points, means and
Student-t intervals; a two-field sweep's parallel coordinates select runs by brushing an axis,
and the compare link carries them; the figure exports open. Screenshots (desktop 1280 px and
phone 390 px) go to test-artifacts/screenshots/sweep-*.png.
"""

import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import httpx
import numpy as np
import pytest
from sweep_data import beta_sweep, two_field_sweep
from test_dashboard import (  # noqa: F401 (browser: a fixture)
    CHROMIUM,
    DIST,
    OVERFLOWING,
    SHOTS,
    browser,
    desktop,
    serving,
    shot,
)

from backend.store import Store

pytestmark = pytest.mark.skipif(
    not DIST.exists() or not Path(CHROMIUM).exists(),
    reason="needs the built dashboard (make test builds it) and Debian's chromium",
)


@pytest.fixture(scope="module")
def site_db(tmp_path_factory) -> str:
    return f"sqlite:///{tmp_path_factory.mktemp('sweeps') / 'sweeps.db'}"


@pytest.fixture(scope="module")
def site(site_db):
    url = site_db
    store = Store(url)
    beta, _ = beta_sweep(store)
    two, _ = two_field_sweep(store)
    with serving(url) as base:
        yield base, beta, two


def _floats(locator, attribute: str) -> list[float]:
    found = locator.evaluate_all("(es, name) => es.map(e => e.getAttribute(name))", attribute)
    return [float(v) for v in found]


def test_the_points_and_intervals_drawn_are_the_apis(site, browser):  # noqa: F811 (browser: the fixture imported above)
    base, beta, _ = site
    view = httpx.get(f"{base}/api/sweeps/{beta}").json()
    context, page, errors = desktop(browser, height=900)
    page.goto(f"{base}/#/sweeps")
    page.wait_for_selector(f'#sweeps tr[data-sweep-id="{beta}"]')
    page.click(f'#sweeps tr[data-sweep-id="{beta}"] a')
    chart = page.locator('svg.sweep-chart[data-field="beta_init"]')
    chart.wait_for()
    (field,) = view["per_field"]
    heights, values = [], []  # every mark's y pixel and the number it stands for
    for v in field["values"]:
        g = chart.locator(f'g.sweep-value[data-value="{v["value"]}"]')
        points = g.locator("circle.sweep-point")
        assert sorted(_floats(points, "data-metric")) == pytest.approx(
            sorted(p["metric"] for p in v["points"])
        )
        heights += _floats(points, "cy")
        values += _floats(points, "data-metric")
        mean = g.locator("path.sweep-mean")
        assert float(mean.get_attribute("data-mean")) == pytest.approx(v["mean"])
        assert int(mean.get_attribute("data-n")) == v["n"] == 2
        interval = g.locator("line.sweep-interval")
        assert float(interval.get_attribute("data-low")) == pytest.approx(v["low"])
        assert float(interval.get_attribute("data-high")) == pytest.approx(v["high"])
        box = mean.bounding_box()
        heights.append(float(mean.evaluate("e => e.getPointAtLength(0).y")) + 6)  # its centre
        values.append(v["mean"])
        assert box["height"] > 0
        # The table under the chart lists the same numbers.
        row = page.locator(f'table.sweep-stats tr[data-value="{v["value"]}"]')
        assert row.locator(".sweep-mean-cell").inner_text() == f"{v['mean']:.1f}"
        assert row.locator(".sweep-interval-cell").inner_text() == (
            f"[{v['low']:.1f}, {v['high']:.1f}]"
        )
    # Drawn where their numbers say: every mark on one linear y scale, higher scores higher.
    slope, offset = np.polyfit(values, heights, 1)
    assert slope < 0 and np.allclose(np.polyval([slope, offset], values), heights, atol=0.5)
    # The runs best first, and Compare takes them all.
    scores = page.locator("#sweep-table td.sweep-run-metric").all_inner_texts()
    assert scores == [f"{r['metric']:.1f}" for r in view["runs"]]
    assert [float(s) for s in scores] == sorted(map(float, scores), reverse=True)
    ids = sorted(r["id"] for r in view["runs"])
    assert (
        page.locator("#sweep-compare")
        .get_attribute("href")
        .endswith(f"runs={','.join(map(str, ids))}")
    )
    shot(page, "sweep-beta-init")
    # Another metric: the page asks the API again and says what it got.
    page.select_option("#sweep-metric", "val_spl")
    val = httpx.get(f"{base}/api/sweeps/{beta}", params={"metric": "val_spl"}).json()
    first = val["per_field"][0]["values"][0]
    page.wait_for_function(
        "t => document.querySelector('table.sweep-stats .sweep-mean-cell')?.textContent === t",
        arg=f"{first['mean']:.1f}",
    )
    assert page.url.endswith(f"#/sweeps/{beta}?metric=val_spl")
    # The exports open: a PDF with no Type 3 font, an SVG whose text is text, a PNG, the CSV.
    page.select_option("#sweep-metric", "test_spl")
    page.wait_for_selector('#sweep-exports a[data-format="pdf"][href*="metric=test_spl"]')
    hrefs = {
        a.get_attribute("data-format"): a.get_attribute("href")
        for a in page.locator("#sweep-exports a").all()
    }
    assert set(hrefs) == {"pdf", "svg", "png", "csv"}
    # (PNG and CSV are the same route, checked in test_sweep_view.py.)
    got = {fmt: httpx.get(base + hrefs[fmt]) for fmt in ("pdf", "svg")}
    assert all(r.status_code == 200 for r in got.values())
    assert got["pdf"].content.startswith(b"%PDF")
    svg_text = ET.fromstring(got["svg"].content).iter("{http://www.w3.org/2000/svg}text")
    assert "beta_init" in [e.text for e in svg_text]
    pdffonts = shutil.which("pdffonts")
    if pdffonts:
        fonts = (
            subprocess.run(
                [pdffonts, "-"], input=got["pdf"].content, capture_output=True, check=True
            )
            .stdout.decode()
            .splitlines()[2:]
        )
        assert fonts and not [f for f in fonts if "Type 3" in f], fonts
    # A run of the sweep links back to it.
    page.goto(f"{base}/#/run/{ids[0]}")
    assert page.locator("#run-sweep-link").get_attribute("href") == f"#/sweeps/{beta}"
    context.close()
    assert not errors, errors


def brush_lr_at(page, tick_text: str) -> None:
    """Drag along the parallel coordinates' lr axis, 12 px either side of its tick."""
    axis = page.locator('#sweep-parcoords g.pc-axis[data-dim="lr"]')
    page.locator("#sweep-parcoords").scroll_into_view_if_needed()  # the mouse moves in view
    tick = axis.locator("g.tick", has_text=tick_text).locator("line").bounding_box()
    brush = axis.locator(".pc-brush .overlay").bounding_box()
    x, y = brush["x"] + brush["width"] / 2, tick["y"] + tick["height"] / 2
    page.mouse.move(x, y - 12)
    page.mouse.down()
    page.mouse.move(x, y + 12, steps=4)
    page.mouse.up()


def test_brushing_an_axis_selects_runs_to_compare(site, browser):  # noqa: F811 (browser: the fixture imported above)
    base, _, two = site
    view = httpx.get(f"{base}/api/sweeps/{two}").json()
    context, page, errors = desktop(browser, height=1000)
    page.goto(f"{base}/#/sweeps/{two}")
    page.wait_for_selector("#sweep-parcoords path.pc-line")
    assert page.locator("#sweep-parcoords path.pc-line").count() == 4
    assert page.locator('svg.sweep-chart[data-field="lr"]').count() == 1
    # Drag along the lr axis over its tick 0.0005: the two runs at lr 0.0005 are kept.
    brush_lr_at(page, "0.0005")
    kept = sorted(r["id"] for r in view["runs"] if r["values"]["lr"] == 0.0005)
    page.wait_for_function(
        "t => document.querySelector('#sweep-selection')?.textContent === t", arg="2 runs selected"
    )
    dim = page.locator("#sweep-parcoords path.pc-line.pc-dim")
    assert sorted(int(i) for i in dim.evaluate_all("es => es.map(e => e.dataset.run)")) == sorted(
        r["id"] for r in view["runs"] if r["id"] not in kept
    )
    selected = page.locator("#sweep-table tr.selected").evaluate_all(
        "rs => rs.map(r => Number(r.dataset.runId))"
    )
    assert sorted(selected) == kept
    compare = page.locator("#sweep-compare")
    assert compare.inner_text() == "Compare 2 runs"
    page.evaluate("window.scrollTo(0, 0)")  # the full-page shot from the top (a sticky bar)
    shot(page, "sweep-parallel")
    compare.click()
    page.wait_for_selector("#paired, .run-chips a")
    assert f"#/compare?runs={kept[0]},{kept[1]}&" in page.url + "&"
    context.close()
    assert not errors, errors


def test_the_sweep_page_fits_a_phone(site, browser):  # noqa: F811 (browser: the fixture imported above)
    base, beta, two = site
    context = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    for sweep, name in ((beta, "sweep-beta-init-phone"), (two, "sweep-parallel-phone")):
        page.goto(f"{base}/#/sweeps/{sweep}")
        page.wait_for_selector("#sweep-table tbody tr")
        page.wait_for_selector("svg.sweep-chart")
        shot(page, name)
        assert page.evaluate(OVERFLOWING) == [], name  # the top bar's five links too
        assert page.evaluate("document.documentElement.scrollWidth") <= 390, name
    context.close()
    assert not errors, errors


def test_the_beta_init_sweep_preset_is_launched_from_the_form(site, browser):  # noqa: F811 (browser: the fixture imported above)
    """The launch form's sweep preset fills the preset, the grid and the seeds; queued, it is
    one sweep of 3 x 2 runs, linked from the runs list, whose page lists them (none scored)."""
    base, _, _ = site
    context, page, errors = desktop(browser, height=900)
    page.goto(f"{base}/#/launch")
    page.wait_for_selector('#sweep-preset option[value="beta_init-smoke"]', state="attached")
    page.select_option("#sweep-preset", "beta_init-smoke")
    assert page.locator("#preset").input_value() == "smoke"
    assert page.locator(".grid-row .grid-field").input_value() == "beta_init"
    assert page.locator(".grid-row .grid-values").input_value() == "0.1, 0.2, 0.3"
    assert page.locator("#seeds").input_value() == "2"
    page.wait_for_function(
        "document.querySelector('#run-count')?.textContent === '6 runs will be queued'"
    )
    before = {s["id"] for s in httpx.get(f"{base}/api/sweeps").json()}
    page.click("#launch")
    page.wait_for_url("**/#/runs")
    (new,) = [s for s in httpx.get(f"{base}/api/sweeps").json() if s["id"] not in before]
    assert (new["name"], new["fields"], new["runs"], new["seeds"]) == (
        "beta_init-smoke",
        ["beta_init"],
        6,
        2,
    )
    # The runs list grouped by sweep links each group's heading to its sweep's page.
    page.select_option("#group-by", "sweep")
    page.click(f'tr.group-row a.sweep-link[href="#/sweeps/{new["id"]}"]')
    page.wait_for_selector("#sweep-table tbody tr")
    assert page.url.endswith(f"#/sweeps/{new['id']}")
    assert page.locator("#sweep-table tbody tr").count() == 6
    assert "No run of this sweep has a score" in page.locator("#sweep-fields").inner_text()
    context.close()
    assert not errors, errors


def _finish(store: Store, run: int, spl: float) -> None:
    from conftest import episode_row

    store.add_episodes(run, [episode_row(str(k), spl, split="test") for k in range(2)])
    store.finish(run, "finished")


def test_the_page_follows_its_runs_live_and_keeps_a_brush(site, site_db, browser):  # noqa: F811 (browser: the fixture imported above)
    """A run of the sweep that finishes shows on the open page (no reload); while runs are
    brushed, the page offers the change instead of redrawing the brush away."""
    from backend.sweeps import base_config, expand

    base, _, _ = site
    store = Store(site_db)
    grid, config = {"beta_init": [0.1, 0.3], "lr": [0.0005, 0.001]}, base_config("smoke", {})
    ids = store.create_runs(expand(config, grid, 1), "smoke", "live", [],
                            {"base_config": config, "grid": grid, "seeds": 1})  # fmt: skip
    for i, run in enumerate(ids[:2]):
        _finish(store, run, 0.2 + 0.2 * i)
    sweep = store.get_run(ids[0]).sweep_id
    context, page, errors = desktop(browser, height=1000)
    page.goto(f"{base}/#/sweeps/{sweep}")
    about = "t => document.querySelector('#sweep-about')?.textContent.includes(t)"
    page.wait_for_function(about, arg="2 of 4 runs scored")
    page.evaluate("window.__notReloaded = true")
    _finish(store, ids[2], 0.7)
    page.wait_for_function(about, arg="3 of 4 runs scored", timeout=20_000)
    badge = page.locator(f'#sweep-table tr[data-run-id="{ids[2]}"] .badge')
    assert badge.inner_text() == "finished"
    assert page.evaluate("window.__notReloaded") is True
    # Brush the lr axis, then finish the last run: the brush stays, a button offers the change.
    page.wait_for_selector("#sweep-parcoords path.pc-line")
    brush_lr_at(page, "0.0005")
    page.wait_for_function(
        "() => / selected$/.test(document.querySelector('#sweep-selection')?.textContent)"
    )
    selected = page.locator("#sweep-selection").inner_text()
    _finish(store, ids[3], 0.9)
    offer = page.locator("#sweep-refresh")
    offer.wait_for(state="visible", timeout=20_000)
    assert page.locator("#sweep-selection").inner_text() == selected  # the brush is kept
    offer.scroll_into_view_if_needed()
    page.screenshot(path=str(SHOTS / "sweep-live-offer.png"))  # the view, not the full page
    assert "3 of 4 runs scored" in page.locator("#sweep-about").inner_text()
    offer.click()
    page.wait_for_function(about, arg="4 of 4 runs scored")
    assert page.locator("#sweep-refresh").is_hidden()
    context.close()
    assert not errors, errors
