"""Limits on what clients hand the backend, shared by the API's request bodies and result bundles
(backend/bundles.py): a bundle is another way in, so its runs get the checks an API create does."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import StringConstraints

from trainer.config import ConfigError, RunConfig

MAX_NAME = 200  # the runs table's name column
# Notes are a paragraph or a page; the run page edits them in place.
MAX_NOTES = 20_000
# Tags are shown in every run list: a few short words, not documents (50 tags of 1 MB made each
# list response 54 MB).
MAX_TAGS = 20
# Refused, not stripped, when they begin or end with a space (or a control character): so the
# rule is a pattern the API's OpenAPI document states, not a strip no schema can say (a tag of
# spaces would pass its minLength, then be empty).
TAG_PATTERN = r"^[^\x00-\x20]([^\x00]*[^\x00-\x20])?$"
# Postgres' text columns cannot hold a NUL character, which JSON can carry ("\u0000"): every
# text a client names is refused with one (a 422 naming the field, not the database's 503).
NO_NUL = r"^[^\x00]*$"
MAX_DATASET = 300  # the runs table's dataset column
Tag = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=TAG_PATTERN)]


def check_data_folder(config: RunConfig, data_dir: Path) -> None:
    """A client's config names no SoundSpaces data outside ``data_dir`` (AVNAV_DATA): a run
    reads what its dataset names, so a path elsewhere would read any folder of this machine."""
    if not config.dataset.startswith("soundspaces:"):
        return
    root = data_dir.resolve()
    folder = config.dataset.removeprefix("soundspaces:")
    if "\x00" in folder or not Path(folder).resolve().is_relative_to(root):  # NUL: no path
        message = f"SoundSpaces data must lie inside AVNAV_DATA ({root})"
        raise ConfigError(f"dataset: {message}", [("dataset", message)])
