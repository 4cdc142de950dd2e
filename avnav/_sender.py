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
        if out.get("episodes_present") and not self._told_present:
            self._told_present = True
            warn(f"run {self.run_id}: {out['episodes_present']} episode(s) were stored already "
                 "(the same split, id and checkpoint): kept once; give log_episode(checkpoint=...) "
                 "to keep each evaluation")  # fmt: skip

    _told_present = False
    most_points = 20_000  # a batch's points; halved while a proxy refuses the size (413)

    def send(self) -> int:
        """Send every unsent line; the number of points sent. A batch the store cannot take
        (it names why: 409, 422) is said and skipped, so it never blocks what follows; one
        refused for who sends it (a wrong token: 401, 403) or how (400) raises ``Refused`` and
        stays in the spool, sent again once that is mended."""
        if self.gone:
            return 0
        self.open()
        sent = 0
        batches = self.spool.unsent(self.most_points)
        for batch, end in batches:
            body = {"owner": self.owner, "points": [], "episodes": [], "floor_plans": []}
            ending = None
            for record in batch:
                body["points"] += record.get("points", ())
                body["episodes"] += record.get("episodes", ())
                body["floor_plans"] += record.get("floor_plans", ())
                ending = record.get("finish", ending)
            try:
                self._answer(self.transport.log(self.run_id, body))
            except Refused as exc:
                if exc.status == 404:
                    self.gone = f"run {self.run_id} no longer exists in {self.transport.describe()}"
                    warn(self.gone + ": nothing more is sent")
                    return sent
                if exc.status == 413 and self.most_points > 1_000:
                    self.most_points //= 2  # a proxy's body limit: smaller batches, from here
                    batches.close()
                    return sent + self.send()
                if exc.status not in (409, 413, 422):
                    raise
                warn(f"run {self.run_id}: a batch of {len(body['points'])} points was refused: "
                     f"{exc}")  # fmt: skip
            if ending is not None:
                try:
                    self.transport.finish(self.run_id, {"owner": self.owner, **ending})
                except Refused as exc:
                    if exc.status != 404:
                        raise
                    self.gone = f"run {self.run_id} no longer exists in {self.transport.describe()}"
                    return sent
                self.finished = True
            self.spool.mark_sent(end)
            sent += len(body["points"])
        return sent

    def heartbeat(self) -> None:
        """Tell the store the script is alive; learn whether it should stop."""
        if self.gone or self.finished:
            return
        self.open()
        self._answer(self.transport.log(self.run_id, {"owner": self.owner}))
