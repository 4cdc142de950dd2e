"""Delivering events (notices.py) to AVNAV_NOTIFY: apprise URLs and plain JSON webhooks.

AVNAV_NOTIFY is a comma list. A plain ``http://`` or ``https://`` URL gets a JSON POST of the
message (notices.run_message's fields, with ``url``: the dashboard's page of the run); any other
URL goes to apprise (``slack://``, ``discord://``, ``mailto://``, ``ntfys://``, ``matrix://``,
``json://`` and ~100 more), as a title and a text with the link.

The ``notifications`` table is the queue: a ``Notifier`` thread in each worker claims the rows
due (one conditional UPDATE each: two workers never both send one), sends them, and marks them
delivered; a target that fails is tried again after 2, 4, 8 s (only the targets that failed),
and after ``tries`` the row is given up and logged as undelivered. A service that is down or
slow costs this thread its timeouts, never the worker's loop or a training process (they run
apart and do not wait on it; docs/BENCHMARKS.md measures it).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import timedelta
from urllib.parse import urlsplit

import httpx
from sqlalchemy import and_, or_, select, update

from .db import StoreError
from .models import Notification, utcnow
from .store import Store

TRIES = 4  # sends of a row to a failing target before it is given up
BACKOFF_S = 2.0  # the wait before the second try; doubled before each next one
TIMEOUT_S = 5.0  # per send
LEASE_S = 300.0  # a claim older than this (its notifier died mid-send) can be taken again
MAX_AGE_S = 3600.0  # older events are not sent (a notifier set up today skips last month's)
BATCH = 10


class DeliveryError(RuntimeError):
    pass


@dataclass(frozen=True)
class Target:
    url: str

    @property
    def label(self) -> str:
        """The URL without what may be secret in it (tokens in paths, passwords)."""
        parts = urlsplit(self.url)
        return f"{parts.scheme}://{parts.hostname or ''}{f':{parts.port}' if parts.port else ''}"

    @property
    def webhook(self) -> bool:
        return urlsplit(self.url).scheme in ("http", "https")

    def send(self, message: dict, timeout_s: float) -> None:
        if self.webhook:
            try:
                r = httpx.post(self.url, json=message, timeout=timeout_s, follow_redirects=False)
            except httpx.HTTPError as exc:
                raise DeliveryError(f"{type(exc).__name__}: {exc}") from None
            if not r.is_success:
                raise DeliveryError(f"HTTP {r.status_code}")
            return
        import apprise

        sender = apprise.Apprise()
        sender.add(self.url)
        kind = {
            "finished": apprise.NotifyType.SUCCESS,
            "failed": apprise.NotifyType.FAILURE,
            "stalled": apprise.NotifyType.WARNING,
        }.get(message["event"], apprise.NotifyType.INFO)
        title = f"AVNav Lab: {message['subject']} {message['event']}"
        body = f"{message['text']}\n{message['url']}"
        if not sender.notify(body=body, title=title, notify_type=kind, timeout=timeout_s):
            raise DeliveryError("apprise could not send it (its log says why)")


def targets(urls: Sequence[str]) -> list[Target]:
    """The targets of AVNAV_NOTIFY; ValueError naming a URL that is neither a webhook nor one
    apprise knows."""
    out = []
    for url in urls:
        target = Target(url)
        if not target.webhook:
            import apprise

            if not apprise.Apprise().add(url):
                raise ValueError(
                    f"AVNAV_NOTIFY: {target.label!r} is neither an http(s):// webhook nor a URL "
                    "apprise knows (https://github.com/caronc/apprise/wiki)"
                )
        out.append(target)
    return out


class Notifier:
    """Delivers the database's due events to ``urls`` from a daemon thread."""

    def __init__(
        self,
        store: Store,
        urls: Sequence[str],
        public_url: str,
        owner: str,
        poll_s: float = 1.0,
        tries: int = TRIES,
        backoff_s: float = BACKOFF_S,
        timeout_s: float = TIMEOUT_S,
    ):
        self.store = store
        self.targets = targets(urls)
        self.public_url = public_url.rstrip("/")
        self.owner = owner
        self.poll_s, self.tries, self.backoff_s, self.timeout_s = (
            poll_s,
            tries,
            backoff_s,
            timeout_s,
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="avnav-notifier", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, wait_s: float = 10.0) -> None:
        """Stop after one last round (the events of the worker's last runs go out), waiting
        for it at most ``wait_s``: a row still in flight then is taken again by another
        notifier once its claim's lease ends."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(wait_s)

    def _loop(self) -> None:
        while True:
            stopping = self._stop.wait(self.poll_s)
            try:
                self.deliver_due()
            except StoreError:
                pass  # the database is away: the worker says so; try again next time
            if stopping:
                return

    def message(self, row: Notification) -> dict:
        return {**row.payload, "url": self.public_url + row.payload["path"],
                "notification_id": row.id}  # fmt: skip

    def claim_due(self) -> list[Notification]:
        """Take the due rows no other notifier holds (each by a conditional UPDATE)."""
        now = utcnow()
        due = and_(
            Notification.delivered_at.is_(None),
            Notification.given_up_at.is_(None),
            Notification.next_at <= now,
            Notification.created_at >= now - timedelta(seconds=MAX_AGE_S),
            or_(
                Notification.claimed_by.is_(None),
                Notification.claimed_at < now - timedelta(seconds=LEASE_S),
            ),
        )
        with self.store.write() as s:
            ids = s.scalars(
                select(Notification.id)
                .where(due)
                .order_by(Notification.id)
                .limit(BATCH)
                .with_for_update(skip_locked=True)
            ).all()
            taken = []
            for i in ids:
                claimed = s.execute(
                    update(Notification)
                    .where(Notification.id == i, due)
                    .values(claimed_by=self.owner, claimed_at=now)
                ).rowcount
                if claimed:
                    taken.append(s.get(Notification, i, populate_existing=True))
            return taken

    def deliver_due(self) -> int:
        """One round: send what is due; how many rows were tried."""
        rows = self.claim_due()
        for row in rows:
            self._deliver(row)
        return len(rows)

    def _deliver(self, row: Notification) -> None:
        message, done, errors = self.message(row), list(row.done or []), []
        for i, target in enumerate(self.targets):
            if i in done:
                continue
            try:
                target.send(message, self.timeout_s)
                done.append(i)
            except Exception as exc:  # any fault of a service is its own, never the worker's
                errors.append(f"{target.label}: {exc}"[:300])
        now, tries = utcnow(), row.tries + 1
        values: dict = {"done": done, "tries": tries, "claimed_by": None, "claimed_at": None}
        if not errors:
            values["delivered_at"] = now
        elif tries >= self.tries:
            values |= {"given_up_at": now, "error": "; ".join(errors)}
            print(f"notification {row.id} ({message['text']}) undelivered after {tries} tries: "
                  f"{'; '.join(errors)}", flush=True)  # fmt: skip
        else:
            wait = self.backoff_s * 2 ** (tries - 1)
            values |= {"next_at": now + timedelta(seconds=wait), "error": "; ".join(errors)}
        with self.store.write() as s:
            s.execute(
                update(Notification)
                .where(Notification.id == row.id, Notification.claimed_by == self.owner)
                .values(**values)
            )
