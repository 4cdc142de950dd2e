"""The ``avnav`` console script: the trainer's commands (and, as they land, the backend's)."""

from __future__ import annotations

from collections.abc import Sequence

from trainer.cli import build_parser, run


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser(), argv)
