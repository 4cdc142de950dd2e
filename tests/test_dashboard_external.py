"""The dashboard with runs trained elsewhere (issue 40), in real headless Chromium against a live
``avnav serve``: a script logging through the ``avnav`` client while its run page is open (its
curves grow, a key of its own charted); imported SoundSpaces runs (two methods x three seeds on
the same episodes, and one of another dataset) on their run page and compared with a paired
verdict (and a refusal); the run list filtered by source.
Screenshots go to test-artifacts/screenshots/external-*.png.
"""

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import httpx
import pytest
from test_dashboard import (  # noqa: F401 (browser: a fixture)
    CHROMIUM,
    DIST,
    ROOT,
    browser,
    desktop,
    serving,
    shot,
)

pytestmark = pytest.mark.skipif(
    not DIST.exists() or not Path(CHROMIUM).exists(),
    reason="needs the built dashboard (make test builds it) and Debian's chromium",
)

# A training script of its own: logs a catalog key and two of its own every 0.2 s until told to
# stop (a file appears), then finishes. It writes its run id to a file once the server has it.
CLIENT = textwrap.dedent(
    """
    import os, sys, time, avnav
    stop, ready = sys.argv[1], sys.argv[2]
    run = avnav.init(name="client-live", config={"method": "my agent", "seed": 1},
                     tags=["cluster"])
    step, deadline = 0, time.time() + 120
    while not os.path.exists(stop) and time.time() < deadline:
        run.log({"train/spl": min(1.0, step / 100), "my/loss": 1 / (1 + step),
                 "my/acc": step / 400, "my/acc, top-1": step / 800}, step=step * 64)
        if run.id is not None and not os.path.exists(ready):
            with open(ready + ".tmp", "w") as f:
                f.write(str(run.id))
            os.replace(ready + ".tmp", ready)
        step += 1
        time.sleep(0.2)
    run.finish()
    """
)

METHODS = {"av-nav": 0.45, "crfn": 0.55}  # each method's mean SPL over the episodes
OTHER = "av-nav mp3d"  # one more run, of another dataset: no comparison with the others
SEEDS = (0, 1, 2)
EPISODES = [f"apartment_{i % 3},{i}" for i in range(24)]  # "scene,episode", as SoundSpaces keys


def soundspaces_folder(root: Path, method: str, seed: int) -> Path:
    """An ss_baselines model folder as its trainer writes it: tb/ with the training curves
    (x: frames) and the val checks' (x: the checkpoint's index; no data/ckpt.N.pth says its
    step), and the test evaluation's episodes, tb/test_stats_{seed}.json:
    {"<scene path>,<episode id>": {"spl", "success"}} (no SNA)."""
    from torch.utils.tensorboard import SummaryWriter

    folder = root / f"{method}-seed{seed}"
    base = METHODS.get(method, 0.4) + 0.03 * (seed * (3 if method == "crfn" else 5) % 4)
    with SummaryWriter(str(folder / "tb")) as w:
        for update in range(0, 60, 10):
            frames = (update + 1) * 750
            w.add_scalar("Environment/Reward", 10 * base * update / 50, frames)
            w.add_scalar("Environment/SPL", base * update / 50, frames)
            w.add_scalar("Environment/Episode_length", 400 - 3 * update, frames)
            w.add_scalar("Policy/Value_Loss", 1 / (update + 1), frames)
        for checkpoint in range(4):
            w.add_scalar("val/spl", base * (checkpoint + 1) / 4, checkpoint)
            w.add_scalar("val/success", min(1.0, 1.4 * base * (checkpoint + 1) / 4), checkpoint)
    stats = {}
    for i, episode in enumerate(EPISODES):
        # The same episodes for every run: each has its difficulty, each run its own noise.
        noise = ((i * 7919 + seed * 104729 + len(method) * 15485863) % 13 - 6) / 60
        spl = round(max(0.0, min(1.0, base + 0.3 * ((i % 5) - 2) / 2 + noise)), 6)
        scene = f"data/scene_datasets/replica/{episode.split(',')[0]}/habitat/mesh_semantic.ply"
        stats[f"{scene},{episode.split(',')[1]}"] = {"spl": spl, "success": float(spl > 0.15)}
    (folder / "tb" / f"test_stats_{seed}.json").write_text(json.dumps(stats))
    return folder


def import_soundspaces(url: str, root: Path) -> dict[str, list[int]]:
    """The seven folders imported (backend.importers.soundspaces); run ids by method."""
    from backend.importers import soundspaces
    from backend.store import Store

    store = Store(url)
    ids: dict[str, list[int]] = {}
    runs = [(m, seed, "replica") for m in METHODS for seed in SEEDS] + [(OTHER, 0, "mp3d")]
    for method, seed, dataset in runs:
        folder = soundspaces_folder(root, method.replace(" ", "-"), seed)
        report = soundspaces.import_folder(
            store,
            folder,
            name=f"{method} seed {seed}",
            overrides={"method": method, "seed": seed, "dataset": dataset},
            tags=("ss-import",),
        )
        ids.setdefault(method, []).extend(report.runs.values())
    return ids


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("external")
    url = f"sqlite:///{folder / 'experiments.db'}"
    ids = import_soundspaces(url, folder / "soundspaces")
    with serving(url, AVNAV_RUNS=str(folder / "runs")) as base:
        yield base, ids, folder


def points(page, selector: str) -> int:
    return int(page.locator(selector).get_attribute("data-points") or 0)


def test_a_client_run_is_charted_live_with_its_own_keys(imported, browser, tmp_path):  # noqa: F811 (browser: the fixture imported above)
    base, _, _ = imported
    script = tmp_path / "train.py"
    script.write_text(CLIENT)
    stop, ready = tmp_path / "stop", tmp_path / "ready"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVNAV_")}
    env.update(AVNAV_URL=base, AVNAV_SPOOL=str(tmp_path / "spool"), PYTHONPATH=str(ROOT))
    process = subprocess.Popen([sys.executable, str(script), str(stop), str(ready)], env=env)
    context, page, errors = desktop(browser)
    try:
        deadline = time.time() + 30
        while not ready.exists():
            assert time.time() < deadline and process.poll() is None, "the script has no run"
            time.sleep(0.1)
        run_id = int(ready.read_text())
        page.goto(f"{base}/#/run/{run_id}")
        # Its own keys as panels of their prefix, the catalog's in theirs, labelled by key.
        loss = '.panel-group[data-prefix="my"] #chart-my-loss'
        page.wait_for_selector(f"{loss} canvas")
        page.wait_for_selector('.panel-group[data-prefix="my"] #chart-my-acc canvas')
        page.wait_for_selector('.panel-group[data-prefix="train"] #chart-train-spl canvas')
        # A key with a comma and a space is fetched and charted as any other.
        odd = '.panel-group[data-prefix="my"] .chart-card[data-key="my/acc, top-1"]'
        page.wait_for_selector(f"{odd} canvas")
        assert page.locator(f"{loss} .u-title").inner_text() == "my/loss"
        assert page.locator(loss).get_attribute("data-x-label") == "step"
        # New points arrive over the run's stream while the page stays open.
        counts, lasts = [], []
        deadline = time.time() + 30
        while time.time() < deadline and len(set(counts)) < 4:
            counts.append(points(page, loss))
            lasts.append(page.locator(loss).get_attribute("data-last"))
            time.sleep(0.5)
        assert len(set(counts)) >= 4 and counts == sorted(counts), counts
        assert len(set(lasts)) >= 3, lasts  # the latest value moves on (1 / (1 + step))
        # Where it comes from, and nothing a run trained here has: no resume, log or 3D viewer.
        assert page.locator("#run-source").inner_text() == "client"
        assert page.locator("#run-status").get_attribute("data-status") == "running"
        assert page.locator("#cancel-run").count() == 1  # the script hears a cancel
        assert page.locator("#resume-run, #download-rrd, #open-rerun, #run-log").count() == 0
        assert page.locator("#betas-card").is_hidden()  # it logged no weights
        assert page.locator("#episodes-card").is_hidden()  # nor episodes
        assert page.locator("#val-card").is_hidden()
        shot(page, "external-client-live")
        # It finishes: the header says so without a reload, and still offers no Resume.
        stop.touch()
        assert process.wait(timeout=60) == 0
        page.wait_for_function(
            "document.querySelector('#run-status')?.dataset.status === 'finished'"
        )
        assert page.locator("#resume-run").count() == 0
        stored = httpx.get(f"{base}/api/runs/{run_id}/metrics", params={"keys": "my/loss"})
        page.wait_for_function(
            f"document.querySelector('#chart-my-loss').dataset.points === "
            f"'{stored.json()['series'][0]['count']}'"
        )
        stored = httpx.get(f"{base}/api/runs/{run_id}/metrics", params={"key": "my/acc, top-1"})
        (series,) = stored.json()["series"]
        assert series["count"] == int(page.locator(odd).get_attribute("data-points")) > 1
        page_text = page.locator("body").inner_text()
        assert "NaN" not in page_text and "null" not in page_text
    finally:
        if process.poll() is None:
            process.kill()
        context.close()
    assert not errors, errors


def test_imported_soundspaces_runs_compare_paired_and_filter_by_source(imported, browser):  # noqa: F811 (browser: the fixture imported above)
    base, ids, _ = imported
    every = sorted(i for group in ids.values() for i in group)
    assert len(every) == 7
    context, page, errors = desktop(browser, height=900)
    try:
        # An imported run's page: every key it logged charted, the eval curves over checkpoint
        # indices labelled so (config.x_axis), its test episodes without paths (no map).
        run = httpx.get(f"{base}/api/runs/{ids['crfn'][0]}").json()
        x_axis = run["config"].get("x_axis") or {}
        assert x_axis, run["config"]
        page.goto(f"{base}/#/run/{run['id']}")
        page.wait_for_selector(".chart-card canvas")
        assert page.locator("#run-source").inner_text() == "soundspaces"
        logged = httpx.get(f"{base}/api/runs/{run['id']}/metrics/keys").json()
        charted = page.locator(".chart-card[data-key]").evaluate_all(
            "cs => cs.map(c => c.dataset.key)"
        )
        assert sorted(charted) == sorted(k for k in logged if not k.startswith("fusion/beta"))
        for key, text in x_axis.items():
            card = page.locator(f'.chart-card[data-key="{key}"]')
            assert card.get_attribute("data-x-label") == text.split(" (")[0]  # short
            assert card.locator(".x-axis-note").inner_text() == f"x: {text}"
        # Its val checks, from the val/* curves (it logged no val episodes), over the same x.
        page.wait_for_selector("#val-card #val-table tr[data-update]")
        assert (
            page.locator("#chart-val").get_attribute("data-x-label")
            == (x_axis["val/spl"].split(" (")[0])
        )
        page.wait_for_selector("#episodes-card table#episodes tr[data-episode-id]")
        page.locator("table#episodes tr[data-episode-id]").first.click()
        page.wait_for_selector("#no-trajectory")
        assert page.locator("#resume-run, #run-log").count() == 0
        header = page.locator(".run-header").inner_text()
        assert "test SPL / SR / SNA" in header and "NaN" not in header and "null" not in header
        page.evaluate("window.scrollTo(0, 0)")
        shot(page, "external-soundspaces-run")
        # The run list filtered by source: the seven imported runs only, each with its badge.
        page.goto(f"{base}/#/runs")
        page.wait_for_selector("table#runs tr[data-run-id]")
        page.select_option("#filter-source", "soundspaces")
        page.wait_for_function(
            "[...document.querySelectorAll('table#runs tbody tr[data-run-id]')]"
            ".every(r => r.querySelector('.source-badge')?.dataset.source === 'soundspaces')"
        )
        rows = page.locator("table#runs tbody tr[data-run-id]")
        shown = sorted(int(r) for r in rows.evaluate_all("rs => rs.map(r => r.dataset.runId)"))
        assert shown == every
        assert "source=soundspaces" in page.url
        shot(page, "external-runs-by-source")
        listed = httpx.get(f"{base}/api/runs", params={"source": "soundspaces"}).json()
        assert sorted(r["id"] for r in listed["items"]) == every
        # Selected like any runs, and compared.
        page.check("input.select-page")
        page.click("#compare-selected")
        page.wait_for_selector("table#results tbody tr th")
        # The paired verdict of one method against the other, on the episodes both walked.
        page.wait_for_selector("#paired-verdict, #paired-refusal")
        page.select_option("#paired-a", "crfn|heard")
        page.select_option("#paired-b", "av-nav|heard")
        page.wait_for_function(
            "document.querySelector('#paired-verdict')?.textContent.startsWith('crfn')"
        )
        verdict = page.locator("#paired-verdict").inner_text()
        assert "test SPL" in verdict and "over 3 seeds" in verdict, verdict
        a, b = (",".join(map(str, ids[m])) for m in ("crfn", "av-nav"))
        want = httpx.get(f"{base}/api/compare", params={"a": a, "b": b}).json()
        assert verdict == want["sentence"] + "."
        # SNA, measured by neither, is not offered for the comparison.
        assert page.locator('#paired-metric option[value="sna"]').is_disabled()
        # SNA was not measured: a dash in its columns, never NaN or null.
        sna = page.locator('table#results td[data-metric="sna"]').all_inner_texts()
        assert sna and set(sna) == {"—"}, sna
        spl = page.locator('table#results td[data-metric="spl"]').all_inner_texts()
        assert all("±" in t for t in spl), spl
        text = page.locator("body").inner_text()
        assert "NaN" not in text and "null" not in text
        page.wait_for_selector("#compare-chart canvas")
        shot(page, "external-soundspaces-compare")
        # Their exports as any runs': Table 1 in each format, the curves as the chart draws them.
        links = page.locator(
            'a.export[data-name="results"], a.export[data-name="curves"][data-format="csv"]'
        ).evaluate_all("as => as.map(a => a.getAttribute('href'))")
        assert len(links) == 4, links
        for href in links:
            got = httpx.get(base + href)
            assert got.status_code == 200 and got.content, href
        # The verdict as a paper cites it: the forest plot and the table of this comparison.
        paired = page.locator("#paired-exports a.export").evaluate_all(
            "as => as.map(a => a.getAttribute('href'))"
        )
        assert len(paired) == 5 and all(f"a={a}&b={b}" in h for h in paired), paired
        for href in paired:
            got = httpx.get(base + href)
            assert got.status_code == 200 and got.content, href
        assert want["sentence"].replace("−", "$-$")[:20] in httpx.get(base + paired[-1]).text
        # Another dataset's group is offered greyed, with the reason, not as a B to pick.
        other = page.locator(f'#paired-b option[value="{OTHER}|heard"]')
        assert other.get_attribute("disabled") is not None
        assert "not comparable (dataset" in other.inner_text(), other.inner_text()
        page.wait_for_selector("#paired-verdict")
        # The source filter, the other way: the runs trained here (none) and back.
        page.goto(f"{base}/#/runs?source=worker")
        page.wait_for_selector("#runs-total")
        page.wait_for_function("document.querySelector('#runs-total').textContent === '0 runs'")
    finally:
        context.close()
    assert not errors, errors
