"""The simulator's command line, run as a user would."""

import json
import os
import subprocess
import sys
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]


def avnav(*args, cwd=ROOT):
    return subprocess.run(
        [sys.executable, "-m", "trainer", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ},
        timeout=600,
    )


def test_help_lists_the_sim_commands():
    r = avnav("sim", "--help")
    assert r.returncode == 0
    for command in ("info", "demo", "prewarm", "export-soundspaces"):
        assert command in r.stdout


def test_demo_writes_maps_and_prints_metrics(tmp_path):
    r = avnav("sim", "demo", "--dataset", "tiny", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "shortest-path: SR 100%  SPL 1.000  SNA 1.000" in r.stdout
    assert "random:" in r.stdout
    image = Image.open(tmp_path / "demo.png")
    assert max(image.size) > 512 and image.mode == "RGB"  # two 512-pixel maps side by side


def test_info_json():
    r = avnav("sim", "info", "--json")
    assert r.returncode == 0, r.stderr
    families = {f["family"]: f for f in json.loads(r.stdout)["families"]}
    assert families["replica-like"]["scenes"] == {"train": 9, "val": 4, "test": 5}
    assert families["mp3d-like"]["spectrogram"] == [65, 26, 2]


def test_prewarm_stores_views(tmp_path):
    r = avnav("sim", "prewarm", "--dataset", "tiny", "--splits", "val", "--sounds", "heard")
    assert r.returncode == 0, r.stderr
    cache = Path(os.environ["AVNAV_CACHE"])
    assert list(cache.glob("sim-v*/scenes/tiny-004/depth.npy"))


def test_prewarm_of_unheard_train_stores_rir_tables_within_the_cap(tmp_path, monkeypatch):
    # 73 sounds at every goal: the goals' RIRs are stored, not a table per (goal, sound); a
    # 40 MB cap holds a few of tiny's (128 KB per view at 16 kHz) and the prewarm says it stopped.
    monkeypatch.setenv("AVNAV_CACHE", str(tmp_path))
    monkeypatch.setenv("AVNAV_SPECTRA_GB", str(40 / 1024))
    args = ("--dataset", "tiny", "--splits", "train", "--sounds", "unheard", "--views", "none")
    r = avnav("sim", "prewarm", *args, "--spectrograms")
    assert r.returncode == 1 and "the store reached its cap" in r.stderr
    assert "RIR tables" in r.stdout, r.stdout
    stored = list(tmp_path.glob("sim-v*/spectra/rirs-*/tiny-*/*.spec"))
    assert stored and not list(tmp_path.glob("sim-v*/spectra/*/tiny-*/*/*.spec"))


def test_mistakes_give_one_clear_line():
    r = avnav("sim", "demo", "--episode", "5000", "--dataset", "tiny")
    assert r.returncode == 2 and "--episode 5000 is outside" in r.stderr
    assert "Traceback" not in r.stderr
    r = avnav("sim", "prewarm", "--splits", "dev")
    assert r.returncode == 2 and "--splits must be a comma list" in r.stderr
    r = avnav("sim", "demo", "--dataset", "nope")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_baselines_json():
    r = avnav("sim", "baselines", "--dataset", "tiny", "--episodes", "40", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert rows["oracle"]["episodes"] == 40 and rows["oracle"]["spl"] == [1.0, 0.0]
    assert 0.0 < rows["random"]["success"][0] < 1.0


def test_a_reader_that_leaves_early_ends_it_quietly():
    """`avnav presets | head -1`: the reader closes the pipe; no traceback, SIGPIPE's status."""
    p = subprocess.Popen(
        [sys.executable, "-m", "backend", "presets"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    p.stdout.close()  # before it writes a line (its imports take a second)
    err = p.stderr.read()
    assert p.wait(timeout=120) == 141, err
    assert err == ""


def test_every_command_s_help_renders():
    """``avnav --help`` and each command's: argparse formats help strings with %, so a bare
    "95 %" in one made ``avnav --help`` a traceback."""
    import argparse

    from backend.cli import add_backend_commands, build_parser

    def parsers(parser):
        yield parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    yield from parsers(sub)

    seen = [p.format_help() for p in parsers(build_parser(add_backend_commands))]
    assert len(seen) > 30 and "95 % Student-t interval" in seen[0]
    r = subprocess.run([sys.executable, "-m", "backend", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "sweep" in r.stdout and "Traceback" not in r.stderr
