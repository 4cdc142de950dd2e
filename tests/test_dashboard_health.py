"""Run health on the dashboard (issue 44): the stalled badge on the runs list and the run page,
and a run's events as toasts and desktop notifications, desktop (1280 px) and phone (390 px).
Screenshots: test-artifacts/screenshots/run-health-*.png."""

from datetime import timedelta

from test_dashboard import browser, pytestmark, serving, shot  # noqa: F401 (a fixture, the skip)

from backend.models import utcnow
from backend.store import Store
from trainer.presets import preset_config

# The Notification API as a browser has it, recording what is shown; permission is asked for
# only by requestPermission (a click on "Desktop alerts").
FAKE_NOTIFICATIONS = """
window.__shown = [];
window.__asked = 0;
class FakeNotification {
  static permission = "default";
  static requestPermission() {
    window.__asked++;
    FakeNotification.permission = "granted";
    return Promise.resolve("granted");
  }
  constructor(title, options) { window.__shown.push({ title, ...options }); }
  close() {}
}
window.Notification = FakeNotification;
"""


def test_a_stalled_run_shows_its_badge_and_events_their_toasts(browser, tmp_path):  # noqa: F811
    url = f"sqlite:///{tmp_path / 'experiments.db'}"
    store = Store(url)
    configs = [preset_config("smoke", seed=i) for i in range(3)]
    sweep = {"base_config": {}, "grid": {}, "seeds": 3}
    stuck, other, third = store.create_runs(configs, name="night sweep", sweep=sweep)
    for run_id in (stuck, other, third):
        assert store.claim(f"w/{run_id}").id == run_id
    store.heartbeat(stuck, f"w/{stuck}", update=412, phase="training", progress=0.4, fps=48.0)
    assert store.mark_stalled(stuck, f"w/{stuck}", utcnow() - timedelta(seconds=140), 140.0)
    with serving(url) as base:
        context = browser.new_context(viewport={"width": 1280, "height": 800})
        context.set_default_timeout(90_000)
        context.add_init_script(FAKE_NOTIFICATIONS)
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{base}/#/runs")
        row = page.locator(f'tr[data-run-id="{stuck}"]')
        assert row.locator(".badge-stalled").inner_text() == "stalled"
        assert page.locator(f'tr[data-run-id="{other}"] .badge-stalled').count() == 0
        assert "no progress since" in row.locator(".badge-stalled").get_attribute("title")
        # Desktop alerts: asked for only on a click, then on.
        assert page.evaluate("window.__asked") == 0
        page.click("#desktop-alerts")
        page.wait_for_selector("text=Desktop alerts on")
        assert page.evaluate("window.__asked") == 1
        page.wait_for_selector("#notices[data-since]", state="attached")
        store.finish(other, "failed", error="RuntimeError: the simulator lost its scene")
        toast = page.locator(".notice-failed")
        toast.wait_for()
        assert f"Run #{other} failed" in toast.inner_text()
        assert "RuntimeError: the simulator lost its scene" in toast.inner_text()
        shown = page.evaluate("window.__shown")  # event 1 (the first stall) came before
        assert [(n["title"], n["tag"]) for n in shown] == [
            (f"AVNav Lab: Run #{other} failed", "avnav-notice-2")
        ]
        # The list's stream clears the badge when the run moves again, with no reload.
        store.heartbeat(stuck, f"w/{stuck}", update=413, phase="training")
        store.clear_stalled(stuck, f"w/{stuck}")
        store.mark_stalled(third, f"w/{third}", utcnow() - timedelta(seconds=130), 130.0)
        page.locator(f'tr[data-run-id="{third}"] .badge-stalled').wait_for()
        page.locator(".notice-stalled").wait_for()
        assert row.locator(".badge-stalled").count() == 0
        shot(page, "run-health-runs-toasts")
        # The run page of the stalled run.
        page.goto(f"{base}/#/run/{third}")
        page.locator("#run-stalled").wait_for()
        shot(page, "run-health-run-stalled")
        # Closing a toast removes it; its link opens the run.
        page.goto(f"{base}/#/runs")
        page.wait_for_selector("#notices[data-since]", state="attached")
        store.finish(stuck, "finished", progress=1.0)
        page.locator(".notice-finished").wait_for()
        page.locator(".notice-finished a").click()
        page.wait_for_url(f"**/#/run/{stuck}")
        assert page.locator(".notice-finished").count() == 0
        assert errors == []
        context.close()

        # A phone: the toasts at the bottom, nothing wider than the screen.
        phone = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True)
        phone.set_default_timeout(90_000)
        page = phone.new_page()
        page.goto(f"{base}/#/run/{third}")
        page.locator("#run-stalled").wait_for()
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        shot(page, "run-health-phone-run-stalled")
        page.goto(f"{base}/#/runs")
        page.locator(f'tr[data-run-id="{third}"] .badge-stalled').wait_for()
        page.wait_for_selector("#notices[data-since]", state="attached")
        store.finish(third, "failed", error="stalled for 1830 s at update 9: killed")
        page.locator(".notice-failed").nth(1).wait_for()  # the run's, and the sweep's end
        box = page.locator("#notices").bounding_box()
        assert box["y"] + box["height"] <= 844 and box["y"] > 844 / 2  # at the bottom
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        shot(page, "run-health-phone-toasts")
        phone.close()
