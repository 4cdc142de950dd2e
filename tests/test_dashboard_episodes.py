"""The run page's episode table while a run evaluates (newest first): a new val check comes in
above the rows being read, and the list stays on them; at the top it shows the new check."""

from conftest import episode_row
from test_dashboard import browser, serving  # noqa: F401 (browser: a fixture)

from backend.store import Store
from trainer.presets import preset_config

FIRST_IN_SIGHT = """() => {
  const box = document.querySelector('.episodes-table').getBoundingClientRect();
  for (const tr of document.querySelectorAll('table#episodes tr[data-id]')) {
    if (tr.getBoundingClientRect().bottom > box.top + 1) return tr.dataset.id;
  }
  return null;
}"""


def test_a_new_val_check_comes_in_above_without_moving_the_rows_in_sight(browser, tmp_path):  # noqa: F811
    url = f"sqlite:///{tmp_path / 'experiments.db'}"
    store = Store(url)
    (run,) = store.create_runs([preset_config("smoke")])
    assert store.claim("w/1").id == run
    store.heartbeat(run, "w/1", update=50, phase="training", progress=0.5, fps=40.0)
    store.add_episodes(run, [episode_row(str(i), 0.5, checkpoint=50) for i in range(40)])
    with serving(url) as base:
        context = browser.new_context(viewport={"width": 1280, "height": 900})
        context.set_default_timeout(90_000)
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{base}/#/run/{run}")
        page.wait_for_selector("table#episodes tr[data-id]")
        # Read further down the list: the row in sight is some row of the update-50 check.
        page.eval_on_selector(".episodes-table", "el => { el.scrollTop = 300; }")
        page.wait_for_timeout(300)
        reading = page.evaluate(FIRST_IN_SIGHT)
        assert reading is not None
        store.heartbeat(run, "w/1", update=100, phase="training", progress=0.9, fps=40.0)
        store.add_episodes(run, [episode_row(str(i), 0.9, checkpoint=100) for i in range(40)])
        group = "document.querySelector('table#episodes tr.group-row th')?.textContent ?? ''"
        page.wait_for_function(f"({group}).startsWith('Checkpoint at update 100')")
        page.wait_for_timeout(300)
        assert page.evaluate(FIRST_IN_SIGHT) == reading  # 40 rows came in above it
        # At the top, the top is where the new rows are.
        page.eval_on_selector(".episodes-table", "el => { el.scrollTop = 0; }")
        store.add_episodes(run, [episode_row(str(i), 0.7, checkpoint=150) for i in range(5)])
        page.wait_for_function(f"({group}).startsWith('Checkpoint at update 150')")
        assert page.eval_on_selector(".episodes-table", "el => el.scrollTop") == 0
        context.close()
    assert not errors, errors
