"""The episode view's "Export video" button in real headless Chromium against a live
``avnav serve``: it renders with a spinner, downloads the MP4 and shows it (a video of the
episode's length); a baseline that lacks the episode gets the API's reason. Screenshots go to
test-artifacts/screenshots/video-episode-view-*.png (desktop 1280 px and phone 390 px).
"""

from pathlib import Path

import pytest
from conftest import episode_row
from test_dashboard import CHROMIUM, DIST, SHOTS, browser, serving  # noqa: F401 (a fixture)
from test_video import oracle_walk

pytestmark = pytest.mark.skipif(
    not DIST.exists() or not Path(CHROMIUM).exists(),
    reason="needs the built dashboard (make test builds it) and Debian's chromium",
)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A finished CRFN smoke run that walked tiny's val episode 0, a concat one that walked it
    too (turning round first) and one that evaluated another episode: (url, their ids, steps)."""
    from backend.store import Store
    from trainer.presets import preset_config
    from trainer.sim import resolve_dataset

    folder = tmp_path_factory.mktemp("video")
    url = f"sqlite:///{folder / 'experiments.db'}"
    store = Store(url)
    ep = resolve_dataset("tiny").episodes("val", "heard")[0]
    path, best = oracle_walk(ep.episode_id)
    x, y, heading = path[0]
    turned = [[x, y, (heading + 90 * k) % 360] for k in range(4)] + path
    configs = [preset_config("smoke", fusion=f) for f in ("crfn", "concat", "concat")]
    ids = store.create_runs(configs)
    common = {"scene_id": ep.scene_id, "shortest_path": best}
    walks = [(ep.episode_id, 1.0, path), (ep.episode_id, 0.6, turned), ("1", 0.2, path)]
    for run, (episode_id, spl, walked) in zip(ids, walks, strict=True):
        store.add_episodes(run, [episode_row(episode_id, spl, trajectory=walked, **common)])
        store.finish(run, "finished")
    with serving(url, AVNAV_RUNS=str(folder / "runs")) as base:
        yield base, ids, len(turned)


def test_export_video_button_downloads_and_shows_the_episode(served, browser):  # noqa: F811 (browser: the fixture imported above)
    base, (run, baseline, other), steps = served
    context = browser.new_context(viewport={"width": 1280, "height": 900}, accept_downloads=True)
    context.set_default_timeout(90_000)  # a loaded 2-core machine is slow, not broken
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{base}/#/run/{run}")
    page.locator("table#episodes tr[data-episode-id]").first.click()
    page.wait_for_selector("#export-video")
    assert not page.is_visible("#video-audio")  # whose sound: a choice only side by side
    # A baseline that never evaluated this episode: the API's reason, no download.
    page.wait_for_selector(f"select#baseline option[value='{other}']", state="attached")
    page.select_option("select#baseline", str(other))
    page.click("#export-video")
    page.wait_for_selector("#video-status .state-error")
    assert f"run {other} has not evaluated episode 0" in page.inner_text("#video-status")
    # Steps per second outside 1..30: said before asking the server.
    page.fill("#video-fps", "0")
    page.click("#export-video")
    assert "1 to 30" in page.inner_text("#video-status")
    # Beside the baseline, 2 steps per second: a spinner, then the file and its preview.
    page.fill("#video-fps", "2")
    page.select_option("select#baseline", str(baseline))
    assert f"beside run #{baseline}" in page.inner_text("#export-video")
    with page.expect_download() as caught:
        page.click("#export-video")
        page.wait_for_selector("#video-status .spinner", state="attached")
    download = caught.value
    assert download.suggested_filename == f"run{run}-vs-run{baseline}-episode0.mp4"
    assert Path(download.path()).read_bytes()[4:8] == b"ftyp"
    page.wait_for_function("document.querySelector('#video-preview')?.readyState >= 1")
    duration = page.evaluate("document.querySelector('#video-preview').duration")
    assert abs(duration - steps / 2) < 0.3, duration  # the longer walk, 2 steps a second
    # The silent versions for slides, linked with the same choices.
    gif = page.locator("a.export[data-format=gif]").get_attribute("href")
    assert gif.endswith(f"video.gif?baseline={baseline}&fps=2&view=depth"), gif
    # The baseline's sound instead: the MP4 asks for it; the silent GIF's link stays as it was.
    assert page.is_visible("#video-audio")
    page.select_option("#video-audio", "baseline")
    with page.expect_request(lambda r: "video.mp4" in r.url) as asked:
        page.click("#export-video")
    assert asked.value.url.endswith(
        f"video.mp4?baseline={baseline}&fps=2&view=depth&audio=baseline"
    )
    page.wait_for_function("document.querySelector('#video-preview')?.readyState >= 1")
    assert page.locator("a.export[data-format=gif]").get_attribute("href") == gif
    SHOTS.mkdir(parents=True, exist_ok=True)  # the episode view, not the whole run page
    page.add_style_tag(content=".topbar { position: static !important; }")  # not drawn over it
    for width in (1280, 390):  # desktop, then the same page on a phone
        page.set_viewport_size({"width": width, "height": 900})
        preview = page.locator("#video-preview").bounding_box()
        assert preview and preview["width"] <= width  # the player fits the screen
        shot = SHOTS / f"video-episode-view-{width}.png"
        page.locator(".episode-detail").screenshot(path=str(shot))
    context.close()
    assert not errors, errors
