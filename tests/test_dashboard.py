"""The dashboard in real headless Chromium (Debian's build, driven by Playwright) against a live
``avnav up`` on a temporary database. Screenshots of every page go to test-artifacts/.
"""

import contextlib
import io
import os
import shutil
import socket
import subprocess
import sys
import time
import wave
from pathlib import Path

import httpx
import pytest

from trainer.config import SECTIONS

ROOT = Path(__file__).resolve().parents[1]
DIST = ROOT / "frontend" / "dist" / "index.html"
SHOTS = ROOT / "test-artifacts" / "screenshots"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"

pytestmark = pytest.mark.skipif(
    not DIST.exists() or not Path(CHROMIUM).exists(),
    reason="needs the built dashboard (make test builds it) and Debian's chromium",
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(base: str, timeout: float = 120, log: Path | None = None) -> None:
    """Until ``base``/api/health answers 200 (an `avnav up` or `serve` has started)."""
    deadline = time.time() + timeout
    while True:
        try:
            if httpx.get(f"{base}/api/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        assert time.time() < deadline, log.read_text() if log else f"{base} did not start"
        time.sleep(0.3)


@contextlib.contextmanager
def serving(database_url: str, port: int | None = None, **extra_env: str):
    """``avnav serve`` (API and dashboard, no worker, no viewer) on a database; yields its URL."""
    port = port or free_port()
    env = {**os.environ, "AVNAV_DATABASE_URL": database_url, "AVNAV_VIEWER_PORT": "off"}
    env.update(extra_env)
    env.pop("AVNAV_TOKEN", None)
    api = subprocess.Popen(
        [sys.executable, "-m", "backend", "serve", "--port", str(port)],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        wait_healthy(base)
        yield base
    finally:
        api.terminate()
        api.wait(timeout=30)


def desktop(browser, height: int = 800):
    """A desktop-sized page (1280 px wide), its context, and the list its script errors go to."""
    context = browser.new_context(viewport={"width": 1280, "height": height})
    context.set_default_timeout(90_000)  # a loaded 2-core CI machine is slow, not broken
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return context, page, errors


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dashboard")
    port = free_port()
    env = {
        **os.environ,
        "AVNAV_DATABASE_URL": f"sqlite:///{folder / 'experiments.db'}",
        "AVNAV_RUNS": str(folder / "runs"),
        "AVNAV_VIEWER_PORT": "0",
        "AVNAV_HEARTBEAT_INTERVAL": "1",
        "AVNAV_TORCH_THREADS": "1",
    }
    env.pop("AVNAV_TOKEN", None)
    log = open(folder / "up.log", "w")
    process = subprocess.Popen(
        [sys.executable, "-m", "backend", "up", "--port", str(port)],
        cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, log=folder / "up.log")
    except AssertionError:
        process.kill()
        raise
    yield base
    process.terminate()
    process.wait(timeout=200)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    context.set_default_timeout(90_000)  # a loaded 2-core CI machine is slow, not broken
    page = context.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    context.close()
    assert not errors, errors


def wall_pixels(locator, tries: int = 20) -> int:
    """Pixels of the walls' colour (topdown.OBSTACLE) in a screenshot of one element, the
    most of a few tries (a screenshot taken as the plan arrives may predate its paint)."""
    import io

    import numpy as np
    from PIL import Image

    from trainer.sim.topdown import OBSTACLE

    best = 0
    for _ in range(tries):
        rgb = np.asarray(Image.open(io.BytesIO(locator.screenshot())).convert("RGB"), dtype=int)
        best = max(best, int((np.abs(rgb - np.array(OBSTACLE)).max(axis=2) <= 8).sum()))
        if best > 200:
            break
        time.sleep(0.25)
    return best


def shot(page, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


def test_launch_watch_open_compare_export(server, page):
    page.goto(f"{server}/#/launch")
    page.wait_for_selector("select#preset option[value=smoke]", state="attached")
    page.select_option("select#preset", "smoke")
    # The config's fields in one card per section, in RunConfig's order.
    cards = page.locator("section.config-section")
    sections = cards.evaluate_all("s => s.map(e => e.dataset.section)")
    assert sections == list(SECTIONS)
    assert page.locator('section[data-section="PPO"] div.field[data-field="num_envs"]').count() == 1
    assert page.locator('section[data-section="model"] div.field[data-field="fusion"]').count() == 1
    page.fill('div.field[data-field="num_updates"] input', "6")
    page.fill('div.field[data-field="eval_interval"] input', "3")
    page.fill('div.field[data-field="eval_episodes"] input', "2")
    page.wait_for_function("document.querySelector('#run-count').textContent.includes('1 run')")
    shot(page, "launch")
    page.click("button#launch")
    page.wait_for_selector('table#runs tr[data-run-id="1"]')
    shot(page, "runs")
    # Status goes queued -> running -> finished without a reload.
    status = page.locator('tr[data-run-id="1"] td.status')
    seen = set()
    deadline = time.time() + 400
    while time.time() < deadline and "finished" not in seen:
        seen.add(status.inner_text().strip())
        time.sleep(0.2)
    assert "finished" in seen and ("running" in seen or "queued" in seen), seen
    # The run page of a queued CRFN run: its beta chart gains points without a reload.
    r = httpx.post(
        f"{server}/api/runs",
        json={"preset": "smoke", "config": {"num_updates": 30, "eval_interval": 10,
                                             "eval_episodes": 2, "checkpoint_interval": 10}},
    )  # fmt: skip
    (second,) = r.json()["ids"]
    page.goto(f"{server}/#/run/{second}")
    # While it runs, the header says what it is doing (training, a val check, ...).
    page.wait_for_function(
        "/^Now: (training|val check of update \\d+)$/.test("
        "document.querySelector('#run-phase')?.textContent ?? '')"
    )
    betas = page.locator("#chart-betas")
    counts = []
    deadline = time.time() + 400
    while time.time() < deadline and (not counts or counts[-1] < 30):
        counts.append(int(betas.get_attribute("data-points") or 0))
        time.sleep(0.5)
    assert counts[-1] == 30 and len(set(counts)) >= 3, counts  # grew in steps, live
    shot(page, "run-live")
    page.goto(f"{server}/#/run/1")
    page.wait_for_selector("#chart-betas canvas")
    page.wait_for_selector("table#episodes tr[data-episode-id]")
    # Each episode's collisions, as the env counted them, in the table's own column.
    col = page.locator("table#episodes th").all_inner_texts().index("collisions")
    shown = {
        int(tr.get_attribute("data-id")): tr.locator("td").nth(col).inner_text()
        for tr in page.locator("table#episodes tr[data-episode-id]").all()
    }
    stored = httpx.get(f"{server}/api/runs/1/episodes", params={"limit": 500}).json()["items"]
    assert shown == {e["id"]: str(e["collisions"]) for e in stored if e["id"] in shown}
    assert any(e["collisions"] > 0 for e in stored)  # a smoke agent bumps into walls
    # Sampled training episodes have their paths too, grouped by the update that logged them.
    page.select_option("select.episode-filter-kind", "train")
    page.wait_for_selector("th:has-text('Training episodes sampled at update')")
    page.locator("table#episodes tr[data-episode-id]").first.click()
    page.wait_for_selector("svg#trajectory path.agent-path", state="attached")  # maybe a line
    page.select_option("select.episode-filter-kind", "eval")
    page.wait_for_selector("th:has-text('Checkpoint at update')")
    # Newest first: the latest val check leads (a long run's first check is its worst);
    # "oldest first" is the order they were logged in.
    val = httpx.get(f"{server}/api/runs/1/episodes", params={"split": "val", "limit": 500})
    checks = sorted({e["checkpoint_update"] for e in val.json()["items"]})
    assert len(checks) >= 2, checks
    page.select_option("select.episode-filter-split", "val")
    first_group = "document.querySelector('table#episodes tr.group-row th')?.textContent ?? ''"
    page.wait_for_function(f"({first_group}).startsWith('Checkpoint at update {checks[-1]} · val')")
    page.select_option("select.episode-filter-order", "logged")
    page.wait_for_function(f"({first_group}).startsWith('Checkpoint at update {checks[0]} · val')")
    page.select_option("select.episode-filter-order", "newest")
    page.select_option("select.episode-filter-split", "")
    # The run's log, as its training process wrote it: its val checks and how it ended.
    page.wait_for_function("document.querySelector('#run-log')?.textContent.includes('finished')")
    assert "val at update 3: SPL" in page.locator("#run-log").inner_text()
    # A panel for another logged key, grouped by its prefix, kept after a reload; removable.
    page.wait_for_selector('#add-panel option[value="ppo/approx_kl"]', state="attached")
    page.select_option("#add-panel", "ppo/approx_kl")
    panel = '.panel-group[data-prefix="ppo"] #chart-ppo-approx_kl'
    page.wait_for_function(f"document.querySelector('{panel}')?.dataset.points === '6'")
    page.reload()
    page.wait_for_function(f"document.querySelector('{panel}')?.dataset.points === '6'")
    assert page.locator('#add-panel option[value="ppo/approx_kl"]').count() == 0
    page.click("#chart-ppo-approx_kl .panel-remove")
    assert page.locator(".panel-group[data-prefix=ppo]").count() == 0
    page.reload()
    page.wait_for_selector("#chart-train-return canvas")
    assert page.locator("#chart-ppo-approx_kl").count() == 0
    # One legend per chart: the latest values while not hovering, the hovered update's on hover.
    card = page.locator("#chart-train-return")
    (ret,) = httpx.get(f"{server}/api/runs/1/metrics", params={"keys": "train/return"}).json()[
        "series"
    ]
    legend = card.locator(".u-legend .u-series .u-value")
    assert legend.all_inner_texts()[:2] == ["latest", f"{ret['y'][-1]:.4g}"]
    box = card.locator(".u-over").bounding_box()
    page.mouse.move(box["x"] + 2, box["y"] + box["height"] / 2)  # over the first update
    page.wait_for_function(
        "document.querySelector('#chart-train-return .u-legend .u-value').textContent === '1'"
    )
    assert legend.nth(1).inner_text() == f"{ret['y'][0]:.4g}"
    page.mouse.move(0, 0)
    # Any panel: a fixed y range, a log scale and full screen (Esc leaves it).
    card.locator(".chart-ymin").fill("-5")
    card.locator(".chart-ymax").fill("5")
    card.locator(".chart-ymax").dispatch_event("change")
    page.wait_for_function("document.querySelector('#chart-train-return').dataset.yMax === '5'")
    assert card.get_attribute("data-y-min") == "-5"
    card.locator(".chart-log").check()
    page.wait_for_function("document.querySelector('#chart-train-return').dataset.yLog === 'true'")
    card.locator(".chart-full").click()
    width = page.viewport_size["width"]
    assert card.bounding_box()["width"] > 0.9 * width
    shot(page, "chart-fullscreen")
    page.keyboard.press("Escape")
    assert card.bounding_box()["width"] < 0.9 * width
    # The val checks, as the API computes them (means and intervals over episodes).
    checks = httpx.get(f"{server}/api/runs/1/evaluations").json()
    assert checks, "run 1 has val checks"
    page.wait_for_selector("#val-table tr[data-update]")
    page.wait_for_selector("#chart-val canvas")
    for check in checks:
        row = page.locator(f'#val-table tr[data-update="{check["update"]}"]')
        for key in ("spl", "success", "sna"):
            want = f"{check[key]:.1f} [{check[key + '_low']:.1f}, {check[key + '_high']:.1f}]"
            assert row.locator(f'td[data-metric="{key}"]').inner_text() == want
    # (A finished run's panel opens on its test episodes; a val one walks a path to draw.)
    page.select_option("select.episode-filter-split", "val")
    page.wait_for_selector("th:has-text('· val ·')")
    page.locator("table#episodes tr[data-episode-id]").first.click()
    page.wait_for_selector("svg#trajectory path.agent-path")
    assert page.locator("svg#trajectory path.shortest-path").count() >= 1
    # The map is drawn on the scene's floor plan: wall-coloured pixels inside it.
    page.wait_for_selector("svg#trajectory g.floor-plan g.walls rect", state="attached")
    assert wall_pixels(page.locator("svg#trajectory")) > 200
    # The heat map of visits: a cell per place the agent stood on, shown on request.
    assert page.locator("svg#trajectory g.visits").get_attribute("visibility") == "hidden"
    page.check("#heat-toggle")
    assert page.locator("svg#trajectory g.visits").get_attribute("visibility") == "visible"
    steps = page.locator("svg#trajectory g.visits rect").evaluate_all(
        "cells => cells.map(c => Number(c.dataset.steps))"
    )
    assert steps and sum(steps) == int(page.locator("#time-slider").get_attribute("max")) + 1
    page.uncheck("#heat-toggle")
    # The depth frame and spectrogram of the chosen step, re-created on request.
    page.wait_for_function("document.querySelector('#frame')?.naturalWidth > 256")
    first_src = page.locator("#frame").get_attribute("src")
    page.locator("#time-slider").fill("1")
    page.wait_for_function(
        f"document.querySelector('#frame').getAttribute('src') !== {first_src!r}"
    )
    # What the agent heard at that step: the player's source is a 1 s stereo WAV.
    src = page.locator("#step-audio").get_attribute("src")
    assert src and src.endswith("audio.wav?t=1"), src
    with wave.open(io.BytesIO(httpx.get(server + src).content)) as w:
        assert w.getnchannels() == 2 and w.getnframes() == w.getframerate()
    page.evaluate("document.querySelector('#step-audio').load()")
    page.wait_for_function("Math.abs(document.querySelector('#step-audio').duration - 1) < 0.01")
    # Play the episode: a step (and its sound) per second, the slider moving along.
    page.locator("#time-slider").fill("0")
    page.click("#play-episode")
    page.wait_for_function("document.querySelector('#time-slider').value === '1'", timeout=5000)
    page.click("#play-episode")  # stop
    assert page.locator("#play-episode").inner_text().startswith("▶")
    shot(page, "run")
    # Compare two runs and export a figure.
    deadline = time.time() + 400
    while time.time() < deadline:
        if httpx.get(f"{server}/api/runs/{second}").json()["status"] == "finished":
            break
        time.sleep(1)
    page.goto(f"{server}/#/compare?runs=1,{second}")
    page.wait_for_selector("#compare-chart canvas")
    page.wait_for_selector("table#results")
    # One run a side: the verdict says its interval is over episodes, not seeds.
    page.wait_for_selector("#paired-verdict")
    verdict = page.locator("#paired-verdict").inner_text()
    assert "no interval over seeds" in verdict and "for these checkpoints only" in verdict
    assert page.locator("#paired-sensitivity").count() == 0  # no seeds' spread to go on
    shot(page, "compare")
    with page.expect_download() as info:
        page.click('a.export[data-format="pdf"]')
    path = info.value.path()
    assert Path(path).read_bytes().startswith(b"%PDF")
    # WYSIWYG: the curves export carries the chart's view (one curve per run, its log scale).
    curves_pdf = '#compare-chart ~ .exports a.export[data-name="curves"][data-format="pdf"]'
    assert "mode=runs" in page.locator(curves_pdf).get_attribute("href")
    page.locator("#compare-chart .chart-log").check()
    page.wait_for_function(f"document.querySelector('{curves_pdf}').href.includes('y_log=true')")
    assert httpx.get(server + page.locator(curves_pdf).get_attribute("href")).status_code == 200
    # A button for every figure and table the API exports here, in each of its formats.
    links = page.locator("a.export").evaluate_all(
        "as => as.map(a => [a.dataset.name, a.dataset.format, a.getAttribute('href')])"
    )
    offered = {(name, fmt) for name, fmt, _ in links}
    tables = {
        (t, f) for t in ("results", "probe-audio", "probe-visual") for f in ("tex", "csv", "json")
    }
    figures = {(n, f) for n in ("curves", "betas") for f in ("pdf", "svg", "png", "csv")}
    assert tables | figures <= offered, (tables | figures) - offered
    for _, _, href in links:
        assert httpx.get(server + href).status_code == 200, href
    # The same test episode (the panel opens on the result) walked by both runs, side by side,
    # exported as a figure.
    page.goto(f"{server}/#/run/1")
    page.wait_for_selector("table#episodes tr[data-episode-id]")
    page.locator("table#episodes tr[data-episode-id]").first.click()
    page.wait_for_selector(f'select#baseline option[value="{second}"]', state="attached")
    page.select_option("select#baseline", str(second))
    page.wait_for_selector('#compare-episode a.export[data-name="trajectories"]')
    # Both sides on their floor plans, at one scale and extent.
    sides = page.locator("#compare-episode .compare-side svg.trajectory")
    assert sides.count() == 2
    page.wait_for_function(
        "document.querySelectorAll('#compare-episode svg.trajectory.with-plan').length === 2"
    )
    assert sides.nth(0).get_attribute("viewBox") == sides.nth(1).get_attribute("viewBox")
    assert all(wall_pixels(sides.nth(i)) > 100 for i in range(2))
    shot(page, "episode-compare")
    with page.expect_download() as info:
        page.click('#compare-episode a.export[data-format="png"]')
    assert Path(info.value.path()).read_bytes().startswith(b"\x89PNG")


def test_a_bad_field_shows_its_error_next_to_it(server, page):
    page.goto(f"{server}/#/launch")
    page.wait_for_selector("select#preset option[value=smoke]", state="attached")
    page.select_option("select#preset", "smoke")
    page.fill('div.field[data-field="beta_init"] input', "-1")
    page.click("button#launch")
    error = page.locator('div.field[data-field="beta_init"] .field-error')
    error.wait_for()
    assert "greater than 0" in error.inner_text()
    assert (
        page.locator('div.field[data-field="beta_init"] input').get_attribute("aria-invalid")
        == "true"
    )
    shot(page, "launch-error")


def test_the_runs_page_stays_usable_with_a_thousand_runs(browser, tmp_path):
    from backend.store import Store
    from trainer.presets import preset_config

    url = f"sqlite:///{tmp_path / 'many.db'}"
    store = Store(url)
    store.create_runs([preset_config("smoke", seed=i) for i in range(990)], preset="smoke")
    store.create_runs([preset_config("smoke", seed=i) for i in range(10)], name="needle")
    with serving(url) as base:
        context, page, _ = desktop(browser)
        t = time.time()
        page.goto(f"{base}/#/runs")
        page.wait_for_selector('table#runs tr[data-run-id="1000"]', timeout=90_000)
        first_page_s = time.time() - t
        assert page.locator("table#runs tbody tr[data-run-id]").count() == 50  # one page
        assert "1000" in "".join(c for c in page.locator("#runs-total").inner_text() if c.isdigit())
        page.get_by_role("button", name="Next ›").click()
        page.wait_for_selector('table#runs tr[data-run-id="950"]', timeout=90_000)
        shot(page, "runs-1000")
        page.fill("input[type=search]", "needle")
        page.wait_for_function(
            "document.querySelectorAll('table#runs tbody tr[data-run-id]').length === 10"
        )
        ids = page.locator("table#runs tbody tr[data-run-id]").evaluate_all(
            "rows => rows.map(r => Number(r.dataset.runId))"
        )
        assert sorted(ids) == list(range(991, 1001))
        context.close()
        assert first_page_s < 20, first_page_s  # loose: usable, not a timing benchmark


def test_an_empty_database_offers_the_shipped_study_in_one_click(browser, tmp_path):
    from conftest import finished_runs

    from backend.bundles import export_runs, import_bundles
    from backend.store import Store

    source = Store(f"sqlite:///{tmp_path / 'source.db'}")
    results = tmp_path / "results"
    runs = finished_runs(source)
    for run in runs:  # a training curve beside the val checks
        source.add_points(run, [(u, 16 * u, "train/spl", u / 10) for u in range(1, 9)])
    export_runs(
        source,
        runs,
        results / "crfn-quick-v1",
        title="CRFN reproduction study",
        claims="crfn:concat,crfn:crfn-nofc",
        sounds="unheard",
    )  # its manifest's claims
    with serving(f"sqlite:///{tmp_path / 'empty.db'}", AVNAV_RESULTS=str(results)) as base:
        context, page, _ = desktop(browser)
        page.goto(f"{base}/#/runs")
        offer = page.get_by_role("button", name="Open the CRFN reproduction study")
        offer.wait_for(timeout=90_000)
        assert "shipped" in page.locator(".shipped-offer").inner_text()
        shot(page, "runs-empty-shipped-offer")
        # While the import runs a note above the table counts the runs already in: one is
        # imported here before the request goes on, and the note's texts are recorded.
        one = tmp_path / "one"
        export_runs(source, runs[:1], one / "crfn-quick-v1")

        def import_one_first(route):
            served = Store(f"sqlite:///{tmp_path / 'empty.db'}")
            import_bundles(served, one / "crfn-quick-v1", ["shipped", "study:crfn-quick-v1"])
            time.sleep(2.5)
            route.continue_()

        page.route("**/api/shipped/*/import", import_one_first)
        page.evaluate(
            """() => { window.__texts = [];
            const note = document.querySelector('#import-progress');
            new MutationObserver(() => window.__texts.push(note.hidden ? '' : note.textContent))
              .observe(note, {attributes: true, childList: true, subtree: true}); }"""
        )
        offer.click()
        page.wait_for_function(
            "document.querySelectorAll('table#runs tbody tr[data-run-id]').length === 4"
        )
        page.wait_for_selector("#import-progress", state="hidden")  # gone when done
        texts = page.evaluate("window.__texts")
        assert "Importing the CRFN reproduction study: 1 of 4 runs imported…" in texts
        assert texts[-1] == ""
        assert page.locator("#filter-tag").input_value() == "study:crfn-quick-v1"
        tags = page.locator("table#runs td.tags").all_inner_texts()
        assert len(tags) == 4 and all("shipped" in t for t in tags)
        shot(page, "runs-shipped-imported")
        # Listed by the study's tag, a note says what the runs are and links their comparison.
        note = page.locator("#study-note")
        assert "The CRFN reproduction study: 4 runs shipped" in note.inner_text()
        assert "best val check" in note.inner_text()
        ids = sorted(int(x) for x in page.locator("table#runs tbody tr[data-run-id]")
                     .evaluate_all("rows => rows.map(r => r.dataset.runId)"))  # fmt: skip
        study_view = (  # seed bands, frames, and its manifest's claims (the primary first)
            "&key=val/spl&mode=groups&band=ci95&axis=env_steps"
            "&claims=crfn:concat,crfn:crfn-nofc&sounds=unheard"
        )
        assert note.locator("#study-compare").get_attribute("href") == (
            "#/compare?runs=" + ",".join(map(str, ids)) + study_view
        )
        page.locator("#filter-tag").fill("other")
        page.wait_for_selector("#study-note", state="hidden")  # only for the study's own tag
        page.locator("#filter-tag").fill("study:crfn-quick-v1")
        note.wait_for()
        # A shipped run's val checks: its bundle keeps no val episodes, so the page draws them
        # from the run's val/spl series (in %, no intervals) and says so.
        run = page.locator("table#runs tbody tr[data-run-id]").first.get_attribute("data-run-id")
        series = httpx.get(f"{base}/api/runs/{run}/metrics", params={"keys": "val/spl"}).json()
        page.goto(f"{base}/#/run/{run}")
        page.wait_for_selector("#val-table tbody tr")
        spl = page.locator('#val-table tbody td[data-metric="spl"]').all_inner_texts()
        assert spl == [f"{100 * v:.1f}" for v in series["series"][0]["y"]] and len(spl) == 8
        assert "val/* metrics" in page.locator("#val-note").inner_text()
        # Compared from the note, the study's runs open on their val SPL (the paper's curve).
        page.goto(f"{base}/#/runs?tag=study:crfn-quick-v1")
        page.locator("#study-compare").click()
        page.wait_for_selector("#compare-key option", state="attached")
        # The page keeps the view and writes the claim it chose as its A and B (once its
        # groups are in: the options above come first).
        page.wait_for_function("location.hash.includes('&a=')")
        view = "#/compare?runs=" + ",".join(map(str, ids)) + study_view.split("&claims=")[0]
        assert view + "&a=" in page.url, page.url
        assert page.locator("#compare-mode").input_value() == "groups"
        assert page.locator("#compare-key").input_value() == "val/spl"
        context.close()
        # Imported once: the offer is gone, and a second import would add nothing.
        (study,) = httpx.get(f"{base}/api/shipped").json()
        assert study["imported"] == study["runs"] == 4


def test_compare_page_shows_a_paired_verdict(browser, tmp_path):
    """Three seeds of CRFN and of concat on the same test episodes (stored directly): the page
    states the API's verdict in words and draws a forest plot with a row per seed pair."""
    import numpy as np
    from conftest import episode_row

    from backend.store import Store
    from trainer.presets import preset_config

    url = f"sqlite:///{tmp_path / 'paired.db'}"
    store = Store(url)
    rng = np.random.default_rng(1)
    for fusion, low in (("crfn", 0.55), ("concat", 0.35)):
        ids = store.create_runs([preset_config("smoke", fusion=fusion, seed=s) for s in range(3)])
        for run in ids:
            spl = rng.uniform(low, low + 0.3, 20)
            store.add_episodes(run, [episode_row(str(k), v, split="test") for k, v in
                                     enumerate(spl)])  # fmt: skip
            probes = [episode_row(str(k), v / 2, split="test", blank=blank, blank_mode="shuffle")
                      for k, v in enumerate(spl) for blank in ("audio", "visual")]  # fmt: skip
            store.add_episodes(run, probes)
    with serving(url) as base:
        expected = httpx.get(f"{base}/api/compare", params={"a": "1,2,3", "b": "4,5,6"}).json()
        context, page, errors = desktop(browser, height=900)
        page.goto(f"{base}/#/compare?runs=1,2,3,4,5,6")
        page.wait_for_selector("#paired-verdict", timeout=90_000)
        verdict = page.locator("#paired-verdict").inner_text()
        assert verdict.startswith("CRFN (β=0.2) − AV-Nav (concat), test SPL:")
        assert "over 3 seeds" in verdict and expected["sentence"] in verdict
        assert ("not significant" in verdict) != expected["significant"]
        # ... and what 3 seeds a side could have found at all.
        found = page.locator("#paired-sensitivity").inner_text()
        sens = expected["sensitivity"]
        assert f"SD {sens['seed_sd']:.1f} points), 3 vs 3 seeds" in found
        assert f"80 % power only if it is at least {sens['detectable']:.1f} points" in found
        rows = page.locator("#forest-plot g.forest-row")
        assert rows.count() == 4  # three seed pairs and the overall difference
        overall = page.locator("#forest-plot g.overall")
        assert float(overall.get_attribute("data-low")) == pytest.approx(
            expected["difference"]["low"]
        )
        # Laid out for a desktop: nothing sticks out of the page (the two probe tables stack
        # when they do not fit side by side), and no two axis labels of the plot overlap.
        page.wait_for_selector("#probe-visual tbody tr")
        width = page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
        assert width[0] <= width[1], width
        boxes = page.locator("#forest-plot text.forest-tick").evaluate_all(
            "ts => ts.map(t => { const b = t.getBoundingClientRect(); return [b.left, b.right] })"
        )
        boxes.sort()
        gaps = [b[0] - a[1] for a, b in zip(boxes[:-1], boxes[1:], strict=True)]
        assert len(boxes) >= 3 and min(gaps) >= 0, boxes
        # ... and they label the whole axis (round values across it), not just zero and ±2.
        plot = page.locator("#forest-plot").bounding_box()
        assert boxes[-1][1] - boxes[0][0] > 0.25 * plot["width"], (boxes, plot)
        # Another metric and margin recompute the verdict.
        page.select_option("#paired-metric", "sna")
        page.wait_for_function(
            "document.querySelector('#paired-verdict')?.textContent.includes('test SNA')"
        )
        shot(page, "compare-paired")
        # The concat runs alone learn no modality weights: no β figure is offered for them.
        page.goto(f"{base}/#/compare?runs=4,5,6")
        page.wait_for_selector('a.export[data-name="curves"]')
        assert page.locator('a.export[data-name="betas"]').count() == 0
        context.close()
        assert not errors, errors


def test_the_runs_table_shows_config_columns_and_groups_by_sweep(browser, tmp_path):
    """A sweep over lr and one over fusion, and two lone runs: the swept fields as columns
    (values as the API sends them), the runs of each sweep (or preset) together, both kept in
    the URL; tags and notes edited in the table."""
    with serving(f"sqlite:///{tmp_path / 'sweeps.db'}") as base:
        for grid in ({"lr": [0.001, 0.0005]}, {"fusion": ["concat", "crfn"]}):
            body = {"preset": "smoke", "config": {}, "grid": grid, "seeds": 1}
            assert httpx.post(f"{base}/api/sweeps", json=body).status_code == 200
        assert httpx.post(f"{base}/api/runs", json={"preset": "smoke"}).status_code == 201
        lone = httpx.post(f"{base}/api/runs", json={"preset": "replica-depth-crfn-nofc"})
        (other,) = lone.json()["ids"]
        context, page, errors = desktop(browser)
        page.goto(f"{base}/#/runs")
        page.wait_for_selector('#add-column option[value="lr"]', state="attached")
        page.select_option("#add-column", "lr")
        page.wait_for_selector('table#runs th[data-field="lr"]')
        cells = page.locator('table#runs td[data-field="lr"]').all_inner_texts()
        listed = httpx.get(f"{base}/api/runs", params={"fields": "lr"}).json()["items"]
        assert cells == [str(i["fields"]["lr"]) for i in listed] and "0.001" in cells
        page.select_option("#group-by", "sweep")
        page.wait_for_selector("table#runs tr.group-row[data-group-by=sweep]")
        groups = page.locator("table#runs tr.group-row").evaluate_all(
            "rows => rows.map(r => r.dataset.group)"
        )
        assert sorted(groups) == ["1", "2", "none"]
        order = page.locator("table#runs tbody tr").evaluate_all(
            "rows => rows.map(r => r.dataset.group ? 'sweep ' + r.dataset.group : r.dataset.runId)"
        )
        for sweep in ("1", "2"):  # its runs follow its header
            i = order.index(f"sweep {sweep}")
            members = [r["id"] for r in listed if r["sweep_id"] == int(sweep)]
            assert sorted(map(int, order[i + 1 : i + 1 + len(members)])) == sorted(members)
        assert "cols=lr" in page.url and "group=sweep" in page.url
        page.reload()
        page.wait_for_selector("table#runs tr.group-row[data-group-by=sweep]")
        assert page.locator('table#runs th[data-field="lr"]').count() == 1
        shot(page, "runs-sweeps")
        # By preset: the smoke runs under one heading, the other preset's run under its own.
        page.select_option("#group-by", "preset")
        page.wait_for_selector("table#runs tr.group-row[data-group-by=preset]")
        headings = page.locator("table#runs tr.group-row th").all_inner_texts()
        assert [t.split(" · ")[0] for t in headings] == [
            "Preset replica-depth-crfn-nofc",
            "Preset smoke",
        ]
        assert headings[1].endswith("5 on this page")
        assert "group=preset" in page.url
        # Tags and notes edited in the table, in a row under the run's; the list stays live.
        page.click(f'tr[data-run-id="{other}"] button.tag-edit')
        editor = page.locator(f'tr.edit-row[data-edit-for="{other}"]')
        editor.locator(".notes-tags").fill("baseline, nofc")
        editor.locator(".notes-text").fill("the w/o FC control")
        shot(page, "runs-grouped-edit")
        editor.locator(".notes-save").click()
        page.wait_for_selector(f'tr.edit-row[data-edit-for="{other}"]', state="detached")
        tags = page.locator(f'tr[data-run-id="{other}"] td.tags button.tag').all_inner_texts()
        assert tags == ["baseline", "nofc"]
        stored = httpx.get(f"{base}/api/runs/{other}").json()
        assert stored["tags"] == ["baseline", "nofc"] and stored["notes"] == "the w/o FC control"
        pencil = page.locator(f'tr[data-run-id="{other}"] button.tag-edit')
        assert pencil.get_attribute("title") == "notes: the w/o FC control"
        page.click('table#runs th[data-field="lr"] .col-remove')
        page.wait_for_function("!document.querySelector('table#runs th[data-field=\"lr\"]')")
        context.close()
        assert not errors, errors


def test_queued_runs_show_when_they_should_be_done(browser, tmp_path):
    """Three finished smoke runs (20 min median) time two queued ones on one worker slot: their
    ETA cells, the line over the list, a group's title and a queued run's page say so, and the
    launch page says what one more would take before it is queued."""
    from conftest import finished_like

    from backend.store import Store
    from trainer.presets import preset_config

    url = f"sqlite:///{tmp_path / 'queue.db'}"
    store = Store(url)
    finished_like(store, [600.0, 1200.0, 1800.0])
    first, second = store.create_runs([preset_config("smoke", seed=s) for s in (5, 6)])
    store.worker_alive("w1", max_parallel=1)
    with serving(url, AVNAV_HEARTBEAT_TIMEOUT="3600") as base:
        context, page, errors = desktop(browser)
        page.goto(f"{base}/#/runs")
        page.wait_for_function("document.querySelector('#runs-queue')?.textContent.length > 0")
        note = page.inner_text("#runs-queue")
        assert note.startswith("· 2 queued · all done in ~40m 0s (about "), note
        assert note.endswith(") on 1 worker slot"), note
        cell = page.locator(f'tr[data-run-id="{first}"] td.eta-queued')
        assert cell.inner_text() == "~20m 0s"
        assert cell.get_attribute("title").split(": ", 1)[1] == (
            "it starts as soon as a worker takes it; it should take ~20m 0s: the median of 3"
            " finished runs of its length (as many updates, envs and evaluations; any fusion,"
            " seed or sound split)"
        )
        later = page.locator(f'tr[data-run-id="{second}"] td.eta-queued')
        assert later.inner_text() == "~40m 0s"
        assert later.get_attribute("title").startswith("done about ")
        assert ": it starts in ~20m 0s;" in later.get_attribute("title")
        page.select_option("#group-by", "preset")
        page.wait_for_selector("table#runs tr.group-row[data-group-by=preset]")
        title = page.inner_text("table#runs tr.group-row th")
        assert title.endswith(" · 5 on this page · done in ~40m 0s"), title
        shot(page, "runs-queue")
        page.goto(f"{base}/#/run/{second}")
        eta = page.locator(".meta-item", has=page.get_by_text("ETA", exact=True))
        page.wait_for_function(
            "[...document.querySelectorAll('.meta-item')].some(m => m.textContent === 'ETA~40m 0s')"
        )
        assert ": it starts in ~20m 0s;" in eta.get_attribute("title")
        # Before a run is queued, the launch page says what it should take, measured here.
        page.goto(f"{base}/#/launch")
        page.wait_for_selector('#preset option[value="smoke"]', state="attached")
        page.select_option("#preset", "smoke")
        page.wait_for_function(
            "document.querySelector('#estimate')?.textContent.startsWith('Measured')"
        )
        text = page.inner_text("#estimate")
        assert text.startswith(
            "Measured here: ~20m 0s per run (the median of 3 finished runs of its length)"
            " · all done in ~1h 0m (about "
        ), text
        assert text.endswith("), after 2 runs ahead, on 1 worker slot."), text
        shot(page, "launch-estimate")
        context.close()
        assert not errors, errors


def test_run_lifecycle_resume_archive_delete_from_the_run_page(browser, tmp_path):
    from backend.store import Store
    from trainer.presets import preset_config

    url = f"sqlite:///{tmp_path / 'lifecycle.db'}"
    store = Store(url)
    a, b = store.create_runs([preset_config("smoke"), preset_config("smoke", fusion="concat")])
    store.finish(a, "failed", error="boom")
    store.finish(b, "cancelled")
    with serving(url) as base:
        context, page, errors = desktop(browser)
        page.goto(f"{base}/#/run/{a}")
        page.click("#resume-run")
        page.wait_for_selector('#run-status[data-status="queued"]')
        assert store.get_run(a).status == "queued"
        page.goto(f"{base}/#/run/{b}")
        # A concat run learns no modality weights: the card says so, naming its method once.
        assert page.locator("#chart-betas").inner_text().endswith("this run uses AV-Nav (concat).")
        page.click("#archive-run")
        page.wait_for_function(
            "document.querySelector('#archive-run')?.textContent === 'Unarchive'"
        )
        assert store.get_run(b).archived_at is not None
        # The run list hides it; its "archived" toggle lists the archived runs instead.
        page.goto(f"{base}/#/runs")
        page.wait_for_selector(f'tr[data-run-id="{a}"]')
        assert page.locator(f'tr[data-run-id="{b}"]').count() == 0
        page.check("#filter-archived")
        page.wait_for_selector(f'tr[data-run-id="{b}"]')
        assert page.locator(f'tr[data-run-id="{a}"]').count() == 0
        shot(page, "runs-archived")
        page.goto(f"{base}/#/run/{b}")
        page.wait_for_selector("#delete-run")
        shot(page, "run-lifecycle")
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-run")
        # Back on the runs list, as it was left (archived shown: the filters stay in the URL).
        page.wait_for_function("location.hash === '#/runs?archived=1'")
        assert store.get_run(b) is None
        context.close()
        assert not errors, errors


def test_selected_runs_are_archived_and_deleted_from_the_runs_table(browser, tmp_path):
    """Archive several runs at once (and back), delete after a confirmation; a queued run
    is refused with its reason and stays, nothing else is touched."""
    from backend.store import Store
    from trainer.presets import preset_config

    url = f"sqlite:///{tmp_path / 'bulk.db'}"
    store = Store(url)
    a, b, queued, kept = store.create_runs([preset_config("smoke", seed=s) for s in range(4)])
    for run in (a, b):
        store.finish(run, "cancelled")
    with serving(url) as base:
        context, page, errors = desktop(browser)
        page.goto(f"{base}/#/runs")
        page.wait_for_selector(f'tr[data-run-id="{a}"]')
        assert page.locator("#archive-selected").is_hidden()  # nothing selected
        for run in (a, b):
            page.check(f'tr[data-run-id="{run}"] input.select-run')
        assert page.inner_text("#archive-selected") == "Archive 2 runs"
        page.click("#archive-selected")
        page.wait_for_selector(f'tr[data-run-id="{a}"]', state="detached")
        assert page.locator(f'tr[data-run-id="{b}"]').count() == 0
        assert all(store.get_run(r).archived_at is not None for r in (a, b))
        # In the archived list: one back, the other deleted for good.
        page.check("#filter-archived")
        page.wait_for_selector(f'tr[data-run-id="{a}"]')
        page.check(f'tr[data-run-id="{a}"] input.select-run')
        assert page.inner_text("#archive-selected") == "Unarchive 1 run"
        page.click("#archive-selected")
        page.wait_for_selector(f'tr[data-run-id="{a}"]', state="detached")
        assert store.get_run(a).archived_at is None
        page.check(f'tr[data-run-id="{b}"] input.select-run')
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-selected")
        page.wait_for_selector(f'tr[data-run-id="{b}"]', state="detached")
        assert store.get_run(b) is None
        # A queued run cannot be deleted: the page says so, the run stays selected and stored.
        page.uncheck("#filter-archived")
        page.wait_for_selector(f'tr[data-run-id="{queued}"]')
        page.check(f'tr[data-run-id="{queued}"] input.select-run')
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-selected")
        page.wait_for_selector(".toast")
        assert f"#{queued}" in page.inner_text(".toast") and "queued" in page.inner_text(".toast")
        assert store.get_run(queued).status == "queued" and store.get_run(kept) is not None
        assert page.is_checked(f'tr[data-run-id="{queued}"] input.select-run')
        context.close()
        assert not errors, errors


def test_a_page_that_lost_the_server_recovers_when_it_returns(browser, tmp_path):
    """A tab left open while the server restarts: the page it moves to cannot load, says how
    to start AVNav Lab, and shows the run by itself once the server is back (no click)."""
    database, port = f"sqlite:///{tmp_path / 'e.db'}", free_port()
    context, page, _ = desktop(browser)
    try:
        with serving(database, port=port) as base:
            r = httpx.post(f"{base}/api/runs", json={"preset": "smoke", "name": "survivor"})
            assert r.status_code == 201, r.text
            page.goto(f"{base}/#/runs")
            page.wait_for_selector('table#runs tr[data-run-id="1"]')
        page.evaluate("location.hash = '#/run/1'")  # the server is down now
        error = page.wait_for_selector(".state-error")
        assert "avnav up" in error.inner_text() and "Retrying in" in error.inner_text()
        shot(page, "server-away")
        with serving(database, port=port):
            page.wait_for_function("document.body.innerText.includes('survivor')", timeout=60_000)
            assert page.locator(".state-error").count() == 0
    finally:
        context.close()


def test_a_database_that_cannot_be_written_is_said_on_every_page(browser, tmp_path):
    """/api/health degraded (its disk full: tests/test_faults.py makes it so for real): a red
    banner says why on every page, and goes once the database takes writes again."""
    import json

    degraded = {"on": True}
    reason = "no space left on device: /data/experiments.db (0 bytes free)"

    def health(route):
        answer = route.fetch()
        body = answer.json()
        if degraded["on"]:
            body |= {"status": "degraded", "reason": reason}
        route.fulfill(response=answer, body=json.dumps(body))

    with serving(f"sqlite:///{tmp_path / 'e.db'}") as base:
        context, page, errors = desktop(browser)
        page.route("**/api/health", health)
        page.goto(f"{base}/#/runs")
        banner = page.locator("#banner-health")
        banner.wait_for(state="visible")
        assert banner.inner_text() == (
            f"The server cannot store results: {reason}. Runs fail until it can."
        )
        shot(page, "banner-database-full")
        page.evaluate("location.hash = '#/launch'")
        assert banner.is_visible()
        degraded["on"] = False  # the next health check (every 5 s) finds it writable
        banner.wait_for(state="hidden", timeout=30_000)
        context.close()
        assert not errors, errors


# Elements that stick out of the viewport, outside any scrolling (or clipping) box.
OVERFLOWING = """() => {
  const width = document.documentElement.clientWidth, out = [];
  for (const el of document.querySelectorAll("body *")) {
    const r = el.getBoundingClientRect();
    if (r.width === 0 || (r.right <= width + 1 && r.left >= -1)) continue;
    let p = el.parentElement, clipped = false;
    for (; p && !clipped; p = p.parentElement)
      clipped = getComputedStyle(p).overflowX !== "visible";
    const where = `${Math.round(r.left)}..${Math.round(r.right)}`;
    if (!clipped) out.push(`${el.tagName}.${el.className} ${where}`);
  }
  return out;
}"""


def settle_to_phone(page, seconds: float = 10.0) -> None:
    """Wait (up to ``seconds``) until the page fits a 390 px screen: charts size themselves to
    their boxes from JavaScript after a resize or a new view, late on a loaded machine. Returns
    either way; the caller's assertions say what sticks out."""
    try:
        page.wait_for_function(
            "document.documentElement.scrollWidth <= 390", timeout=seconds * 1000
        )
    except Exception:  # playwright's TimeoutError: the assertions after it report
        pass


def test_every_page_fits_a_phone(server, browser):
    """390 x 844: nothing wider than the screen on the runs, launch, run (a finished run with
    episodes and a trajectory open) and compare pages; tables scroll inside their boxes."""
    r = httpx.post(f"{server}/api/runs", json={"preset": "smoke", "name": "phone",
                                               "config": {"num_updates": 4, "eval_interval": 2,
                                                          "eval_episodes": 2}})  # fmt: skip
    (run,) = r.json()["ids"]
    deadline = time.time() + 400
    while httpx.get(f"{server}/api/runs/{run}").json()["status"] != "finished":
        assert time.time() < deadline, "the smoke run did not finish"
        time.sleep(1)
    context = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True)
    context.set_default_timeout(90_000)
    page = context.new_page()
    try:
        for name, route, ready in [
            ("runs", "#/runs", f'table#runs tr[data-run-id="{run}"]'),
            ("launch", "#/launch", "select#preset option[value=smoke]"),
            ("run", f"#/run/{run}", "table#episodes tr[data-episode-id]"),
            ("compare", f"#/compare?runs={run}", "table#results"),
        ]:
            page.goto(f"{server}/{route}")
            page.wait_for_selector(ready, state="attached")
            if name == "run":
                page.locator("table#episodes tr[data-episode-id]").first.click()
                page.wait_for_selector("svg#trajectory g.floor-plan rect", state="attached")
            settle_to_phone(page)  # charts size themselves to their boxes
            shot(page, f"phone-{name}")
            assert page.evaluate(OVERFLOWING) == [], name
            assert page.evaluate("document.documentElement.scrollWidth") <= 390, name
    finally:
        context.close()


def test_tags_and_notes_are_edited_on_the_run_page_and_persist(browser, tmp_path):
    with serving(f"sqlite:///{tmp_path / 'e.db'}") as base:
        r = httpx.post(f"{base}/api/runs", json={"preset": "smoke", "name": "notes"})
        (run,) = r.json()["ids"]
        context, page, _ = desktop(browser)
        try:
            page.goto(f"{base}/#/run/{run}")
            page.click("details.notes-card > summary")
            page.fill("#run-tags", "ablation, réseau ,, ablation")
            page.fill("#run-notes", "first try at beta_init 0.2")
            page.click("#save-notes")
            page.wait_for_function(
                "document.querySelector('#notes-status').textContent === 'Saved.'"
            )
            page.reload()
            page.wait_for_selector("#run-tags", state="attached")
            assert page.input_value("#run-tags") == "ablation, réseau"
            assert page.input_value("#run-notes") == "first try at beta_init 0.2"
            assert httpx.get(f"{base}/api/runs/{run}").json()["tags"] == ["ablation", "réseau"]
            # A tag over the limit: the page says what is wrong and nothing stored changes.
            page.fill("#run-tags", "x" * 65)
            page.click("#save-notes")
            page.wait_for_function(
                "document.querySelector('#notes-status').textContent.startsWith('Not saved')"
            )
            assert "64" in page.inner_text("#notes-status")
            assert httpx.get(f"{base}/api/runs/{run}").json()["tags"] == ["ablation", "réseau"]
            page.goto(f"{base}/#/runs")
            page.wait_for_selector(f'table#runs tr[data-run-id="{run}"] td.tags button.tag')
            assert "réseau" in page.inner_text(f'table#runs tr[data-run-id="{run}"] td.tags')
            # The list's filters live in the URL: a link opens the filtered list as it was.
            (other,) = httpx.post(f"{base}/api/runs", json={"preset": "smoke"}).json()["ids"]
            page.goto(f"{base}/#/runs?tag=r%C3%A9seau")
            page.reload()
            page.wait_for_selector(f'table#runs tr[data-run-id="{run}"]')
            assert page.locator(f'table#runs tr[data-run-id="{other}"]').count() == 0
            assert page.input_value("#filter-tag") == "réseau"
            page.select_option("#filter-status", "queued")
            page.wait_for_function("location.hash.includes('status=queued')")
            assert "tag=r%C3%A9seau" in page.evaluate("location.hash")
        finally:
            context.close()
