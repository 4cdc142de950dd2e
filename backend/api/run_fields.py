"""RunConfig fields as requests carry them: ``config`` (fields on top of a preset) and a sweep's
``grid`` (fields to lists of values).

Both are built from RunConfig itself, each field optional, with its own type and bounds, and
unknown fields refused, so the OpenAPI document states every rule of a single field and FastAPI
checks them (a 422 naming ``config.<field>``). What no schema can state, how fields go together
(``num_mini_batch`` divides ``num_envs``, a modality probe needs both modalities, ...), is
checked when the runs are made (a 409: trainer/config.py).
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    StringConstraints,
    create_model,
)

from trainer.config import RESUMABLE, RunConfig
from trainer.sim import FAMILIES

from ..inputs import MAX_DATASET

# RunConfig's own check of `dataset` (a family, or SoundSpaces data), as a pattern the document
# states. The family names are plain words and hyphens: nothing in them needs escaping.
DATASET = rf"^(?:(?:{'|'.join(FAMILIES)})$|soundspaces:[^\x00]*$)"  # no NUL (inputs.NO_NUL)


def _no_default(schema: dict[str, Any]) -> None:
    # An unset field keeps the preset's value: no default to document (null is not allowed).
    schema.pop("default", None)


class _Fields(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def _no_bool(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("a number, not true / false")
    return value


def _typed(name: str) -> Any:
    """A RunConfig field's type with its bounds (and the check of ``dataset`` as a pattern)."""
    field = RunConfig.model_fields[name]
    metadata = [*field.metadata]
    if name == "dataset":
        metadata.append(StringConstraints(pattern=DATASET, max_length=MAX_DATASET))
    if field.annotation in (bool, float):
        # As the document says: no 0 / 1 for a boolean, no false for a number (read as 0.0).
        metadata.append(Strict())
    elif field.annotation is int:  # 23.0 is an integer to JSON Schema, true is not
        metadata.append(BeforeValidator(_no_bool))
    return Annotated[(field.annotation, *metadata)] if metadata else field.annotation


def _config_field(name: str) -> tuple[Any, Any]:
    description = RunConfig.model_fields[name].description
    return _typed(name), Field(None, description=description, json_schema_extra=_no_default)


def _grid_field(name: str) -> tuple[Any, Any]:
    return list[_typed(name)], Field(
        None, min_length=1, description=f"values of {name}", json_schema_extra=_no_default
    )


RunConfigFields = create_model(
    "RunConfigFields",
    __base__=_Fields,
    __module__=__name__,
    __doc__="RunConfig fields on top of the preset (GET /api/config/schema describes them).",
    **{name: _config_field(name) for name in RunConfig.model_fields},
)

SweepGrid = create_model(
    "SweepGrid",
    __base__=_Fields,
    __module__=__name__,
    __doc__="RunConfig field -> the values to sweep over (a non-empty list of valid values).",
    **{name: _grid_field(name) for name in RunConfig.model_fields},
)

# What a resume may change (trainer/config.py RESUMABLE), each optional; any other field: 422.
ResumeFields = create_model(
    "ResumeFields",
    __base__=_Fields,
    __module__=__name__,
    __doc__="RunConfig fields a resume may change (e.g. a smaller lr after a run diverged).",
    **{name: _config_field(name) for name in RESUMABLE},
)


def given(fields: BaseModel) -> dict[str, Any]:
    """The fields a request set, as RunConfig reads them."""
    return fields.model_dump(exclude_unset=True)
