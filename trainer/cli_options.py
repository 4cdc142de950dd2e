"""What the command families share: option types and argparse parents for the options that
several sub-commands take (``trainer/cli.py``, ``trainer/sim_cli.py``, ``backend/cli.py``)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

SOUND_CHOICES = ("heard", "unheard", "unheard-original")


def csv_choices(kind: str, allowed: Sequence[str]):
    """An option type: a comma list of ``allowed`` values (at least one), as a tuple."""

    def parse(text: str) -> tuple[str, ...]:
        items = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [x for x in items if x not in allowed]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"{kind} must be a comma list of {', '.join(allowed)}")
        return items

    return parse


def family_names() -> list[str]:
    from .sim import FAMILIES

    return sorted(FAMILIES)


def json_output(what: str = "print JSON") -> argparse.ArgumentParser:
    """``--json``: machine-readable output instead of the text for people."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--json", action="store_true", help=what)
    return parent


def fixed_episodes(seed_help: str) -> argparse.ArgumentParser:
    """``--split``, ``--episodes`` and ``--seed`` of a command that plays the fixed episodes."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--split", choices=("val", "test"), default="val")
    parent.add_argument("--episodes", type=int, help="first N episodes (default: all)")
    parent.add_argument("--seed", type=int, default=0, help=seed_help)
    return parent


def config_sources() -> argparse.ArgumentParser:
    """``--preset``, ``--config`` and ``--set``: where a run's RunConfig comes from (train,
    submit)."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--preset", help="a preset name (see `avnav presets`)")
    parent.add_argument(
        "--config", help="a JSON file of RunConfig fields (over the preset, if any)"
    )
    parent.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a field (repeatable)"
    )
    return parent
