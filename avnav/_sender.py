"""Sends a spool to the store: the live run's background thread and ``avnav sync`` both use it."""

from __future__ import annotations

import sys

from ._spool import Spool
from ._transport import Refused


def warn(text: str) -> None:
    print(f"avnav: {text}", file=sys.stderr, flush=True)


class Sender:
    """Opens the spool's run in the store, then sends its unsent lines in order. Every call may
    raise ``Unreachable`` (try again later: nothing is lost, the lines stay unsent)."""

    def __init__(self, spool: Spool, transport, owner: str):
        self.spool = spool
        self.transport = transport
        self.owner = owner
        self.run_id: int | None = None
        self.status: str | None = None
        self.cancel_requested = False
        self.finished = False  # the store has the spool's finish line
        self.gone: str | None = None  # why the store will take nothing more (a deleted run)

    def open(self) -> int:
        if self.run_id is None:
            out = self.transport.open({**self.spool.spec(), "owner": self.owner})
            self.run_id, self.status = out["id"], out["status"]
            self.cancel_requested = out["cancel_requested"]
        return self.run_id

    def _answer(self, out: dict) -> None:
        self.status, self.cancel_requested = out["status"], out["cancel_requested"]
        for problem in out.get("problems", ()):
            warn(f"run {self.run_id}: skipped {problem}")

    def send(self) -> int:
        """Send every unsent line; the number of points sent."""
        if self.gone:
            return 0
        self.open()
        sent = 0
        for batch, end in self.spool.unsent():
            body = {"owner": self.owner, "points": [], "episodes": [], "floor_plans": []}
            ending = None
            for record in batch:
                body["points"] += record.get("points", ())
                body["episodes"] += record.get("episodes", ())
                body["floor_plans"] += record.get("floor_plans", ())
                ending = record.get("finish", ending)
            try:
                self._answer(self.transport.log(self.run_id, body))
                if ending is not None:
                    self.transport.finish(self.run_id, {"owner": self.owner, **ending})
                    self.finished = True
            except Refused as exc:
                if exc.status == 404:
                    self.gone = f"run {self.run_id} no longer exists in {self.transport.describe()}"
                    warn(self.gone + ": nothing more is sent")
                    return sent
                # Not storable, and never will be: said, and not sent again (it would block
                # everything after it).
                warn(
                    f"run {self.run_id}: a batch of {len(body['points'])} points was refused: {exc}"
                )
            self.spool.mark_sent(end)
            sent += len(body["points"])
        return sent

    def heartbeat(self) -> None:
        """Tell the store the script is alive; learn whether it should stop."""
        if self.gone or self.finished:
            return
        self.open()
        self._answer(self.transport.log(self.run_id, {"owner": self.owner}))
