"""The run page's System panel and a diverged run's resume in headless Chromium (issue 44):
a failed run that logged system/* series (a GPU's too) and recorded its machine, on a live
``avnav serve``. Screenshots (desktop 1280 px, phone 390 px) go to test-artifacts/."""

import math

import pytest
from test_dashboard import SHOTS, browser, desktop, serving  # noqa: F401  (browser: a fixture)

from backend.store import Store
from trainer.presets import preset_config
from trainer.system_metrics import machine_record

UPDATES = 40
REASON = "loss became NaN at update 41; the run stopped before the update changed its weights"


def system_points(update: int) -> list[tuple[int, int, str, float]]:
    wave = math.sin(update / 5)
    values = {
        "system/cpu_percent": 150 + 40 * wave,
        "system/rss_mb": 800 + 3 * update,
        "system/threads": 21,
        "system/load_1m": 3 + wave,
        "system/disk_free_gb": 75 - update / 100,
        "system/spectra_disk_free_gb": 75 - update / 100,
        "system/sim_wait_share": 0.4 + 0.1 * wave,
        "system/gpu0/util": 60 + 30 * wave,
        "system/gpu0/mem_mb": 5000 + 10 * update,
        "system/gpu0/temp_c": 55 + 5 * wave,
    }
    return [(update, update * 16, k, float(v)) for k, v in values.items()]


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    """A run that sampled its system metrics for 40 updates, then diverged."""
    url = f"sqlite:///{tmp_path_factory.mktemp('system') / 'experiments.db'}"
    store = Store(url)
    (run_id,) = store.create_runs([preset_config("smoke")], name="diverged")
    run = store.claim("w/1")
    store.record_config(run_id, "w/1", preset_config("smoke"), machine=machine_record())
    rows = [p for u in range(1, UPDATES + 1) for p in system_points(u)]
    rows += [(u, u * 16, "loss/value", 1 / u) for u in range(1, UPDATES + 1)]
    store.add_points(run.id, rows)
    store.finish(run_id, "failed", error=REASON)
    with serving(url) as base:
        yield base, store, run_id


def unstick(page) -> None:
    """The sticky top bar would cover an element's screenshot: it scrolls away for it."""
    page.add_style_tag(content=".topbar { position: static !important; }")


def test_the_system_panel_charts_every_system_key_and_the_machine(browser, diverged):  # noqa: F811
    base, store, run_id = diverged
    context, page, errors = desktop(browser, height=900)
    try:
        page.goto(f"{base}/#/run/{run_id}")
        card = page.locator("#system-card")
        card.wait_for(state="visible")
        charts = card.locator(".chart-card[data-points]")
        charts.nth(9).wait_for()
        keys = [charts.nth(i).get_attribute("data-key") for i in range(charts.count())]
        assert keys[:3] == ["system/cpu_percent", "system/rss_mb", "system/threads"]
        assert sorted(keys) == sorted(k for _, _, k, _ in system_points(1))  # loss/value: not here
        assert {charts.nth(i).get_attribute("data-points") for i in range(10)} == {str(UPDATES)}
        rss = card.locator('[data-key="system/rss_mb"]')
        assert float(rss.get_attribute("data-last")) == 800 + 3 * UPDATES
        assert "memory, RSS (MiB)" in rss.inner_text()
        assert "GPU 0 temperature" in card.inner_text()
        machine = machine_record()
        assert machine["cpu_model"] in page.locator("#run-machine").inner_text()
        assert f"{machine['cores']} cores" in page.locator("#run-machine").inner_text()
        assert "loss became NaN at update 41" in page.locator(".run-header").inner_text()
        SHOTS.mkdir(parents=True, exist_ok=True)
        unstick(page)
        card.scroll_into_view_if_needed()
        card.screenshot(path=str(SHOTS / "run-system-desktop.png"))
        page.locator(".run-header").screenshot(path=str(SHOTS / "run-diverged-header-desktop.png"))
        assert not errors
    finally:
        context.close()

    context = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True)
    try:
        page = context.new_page()
        page.goto(f"{base}/#/run/{run_id}")
        card = page.locator("#system-card")
        card.locator('.chart-card[data-key="system/gpu0/temp_c"][data-points]').wait_for()
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        unstick(page)
        card.scroll_into_view_if_needed()
        card.screenshot(path=str(SHOTS / "run-system-phone.png"))
    finally:
        context.close()


def test_resume_with_a_smaller_lr_from_the_run_page(browser, diverged):  # noqa: F811
    base, store, run_id = diverged
    context, page, errors = desktop(browser)
    try:
        page.goto(f"{base}/#/run/{run_id}")
        page.locator("#resume-lr").fill("0")  # refused by the API: said, and still failed
        page.locator("#resume-run").click()
        page.locator(".run-header .state-error").wait_for()
        assert "lr" in page.locator(".run-header .state-error").inner_text()
        assert store.get_run(run_id).status == "failed"
        page.locator("#resume-lr").fill("0.0001")
        page.locator("#resume-run").click()
        page.wait_for_function("!document.querySelector('#resume-run')")
        run = store.get_run(run_id)
        assert run.status == "queued" and run.config["lr"] == 1e-4
        assert not errors
    finally:
        context.close()
