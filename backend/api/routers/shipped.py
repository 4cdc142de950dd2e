"""Studies shipped as result bundles (``results/<name>/``): listed, and imported in one click."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from ...bundles import BundleError, import_bundles, read_manifest
from ...models import Run
from ...settings import Settings
from ...store import Store
from ..deps import get_settings, get_store, require_token
from ..schemas import ShippedImport, ShippedStudy

router = APIRouter(prefix="/api/shipped", tags=["shipped"])


def _studies(settings: Settings) -> dict[str, dict]:
    """name -> manifest of every readable bundle folder under the results folder."""
    root = settings.results_dir
    found = {}
    for folder in sorted(root.iterdir()) if root.is_dir() else ():
        if (folder / "manifest.json").is_file():
            try:
                found[folder.name] = read_manifest(folder)
            except BundleError:
                continue  # a broken or newer bundle is not offered (the CLI says why)
    return found


@router.get("", response_model=list[ShippedStudy])
def list_shipped(store: Store = Depends(get_store), settings: Settings = Depends(get_settings)):
    """The shipped studies, with how many of their runs this database already holds."""
    out = []
    for name, manifest in _studies(settings).items():
        runs = manifest.get("runs", [])
        with store.read() as s:
            present = (
                s.scalars(select(Run.id).where(Run.bundle_id.in_(runs)).order_by(Run.id)).all()
                if runs
                else []
            )
        out.append(
            {
                "name": name,
                "title": manifest.get("title") or name,
                "runs": len(runs),
                "imported": len(present),
                "tag": f"study:{name}",
                "run_ids": list(present),
                "claims": manifest.get("claims"),
                "sounds": manifest.get("sounds"),
            }
        )
    return out


@router.post("/{name}/import", response_model=ShippedImport, dependencies=[Depends(require_token)])
async def import_shipped(
    name: str, store: Store = Depends(get_store), settings: Settings = Depends(get_settings)
):
    """Import a shipped study's runs (idempotent), tagged ``shipped`` and ``study:<name>``."""
    if name not in _studies(settings):  # only listed names: no path from the request is opened
        raise HTTPException(404, f"no shipped study {name!r} (GET /api/shipped lists them)")
    folder = settings.results_dir / name
    tags = ["shipped", f"study:{name}"]
    try:
        report = await run_in_threadpool(import_bundles, store, folder, tags, settings.data_dir)
    except BundleError as exc:  # the request is right; the study on this server is not
        raise HTTPException(409, str(exc)) from None
    return {
        "name": name,
        "tag": f"study:{name}",
        "imported": len(report.imported),
        "present": len(report.present),
        "run_ids": sorted([*report.imported.values(), *report.present.values()]),
    }
