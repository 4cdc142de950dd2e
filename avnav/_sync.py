"""``avnav sync DIR``: send what spools still hold (runs logged while the store was unreachable)."""

from __future__ import annotations

import os
import socket
import uuid
from pathlib import Path

from ._sender import Sender
from ._spool import Spool, spools
from ._transport import Refused, transport


def sync(folder: str | os.PathLike, url: str | None = None, token: str | None = None) -> list[dict]:
    """Send every run spool in ``folder`` (a spool, or a folder of them); per run what was sent.
    A spool without its finish line (its script was killed) ends its run as failed, saying so;
    one a live script still holds is left to it (``busy``).
    Sent spools are removed; one whose run the store refuses to open stays (``refused``).
    Raises ``Unreachable`` when the store cannot be reached (nothing is lost: sync again
    later)."""
    store = transport(url, token)
    out = []
    for path in spools(Path(folder)):
        spool = Spool(path)
        if not spool.hold():  # its script is still logging: it sends the spool itself
            out.append({"spool": str(path), "run": None, "points": 0, "gone": None,
                        "busy": True})  # fmt: skip
            continue
        owner = f"sync:{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        sender = Sender(spool, store, owner)
        try:
            points = sender.send()
        except Refused as exc:  # this spool's run cannot go (its key is another's): the rest can
            out.append({"spool": str(path), "run": sender.run_id, "points": 0, "gone": None,
                        "busy": False, "refused": str(exc)})  # fmt: skip
            spool.close()
            continue
        if not sender.finished and not sender.gone:
            sender.transport.finish(sender.run_id, {
                "owner": owner, "status": "failed",
                "error": "its script ended without finish() (sent later by avnav sync)",
            })  # fmt: skip
        out.append({"spool": str(path), "run": sender.run_id, "points": points,
                    "gone": sender.gone, "busy": False})  # fmt: skip
        spool.close()
        if not sender.gone:
            import shutil

            shutil.rmtree(path, ignore_errors=True)
    return out


def said(row: dict) -> str:
    """What ``sync`` did with one spool, in one line (the CLI's and ``python -m avnav``'s)."""
    if row.get("busy"):
        return f"{row['spool']}: in use by a live script (it sends it): left alone"
    if row.get("refused"):
        return f"{row['spool']}: refused, kept: {row['refused']}"
    return f"{row['spool']}: run {row['run']}, {row['points']:,} points sent"
