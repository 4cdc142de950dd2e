"""SQLite: metric point and episode ids are never reused (AUTOINCREMENT).

Live streams resume from the highest id a client has seen (``Last-Event-ID``). Without
AUTOINCREMENT, SQLite hands out max(id) + 1, so after a resume deletes the newest points the
next ones would reuse their ids and a reconnecting client would skip them. Postgres sequences
never reuse ids: nothing to do there.

Revision ID: 0003
Revises: 0002
"""

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

TABLES = ("metric_points", "episodes")


def _recreate(autoincrement: bool) -> None:
    if op.get_bind().dialect.name != "sqlite":
        return
    for table in TABLES:
        with op.batch_alter_table(
            table, recreate="always", table_kwargs={"sqlite_autoincrement": autoincrement}
        ):
            pass


def upgrade() -> None:
    _recreate(True)


def downgrade() -> None:
    _recreate(False)
