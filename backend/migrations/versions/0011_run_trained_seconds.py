"""Runs: the seconds their attempts have trained, as each attempt's process measured it (what
times the queue's forecast). Finished runs of one attempt trained here get their start to end.

Revision ID: 0011
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("trained_seconds", sa.Float, nullable=False, server_default="0"))
    # Before this column, a run of one attempt that finished here trained from its start to
    # its end. Not told apart: a run `avnav resume` queued again (it starts its attempts anew,
    # so it looks like one attempt) gets its start to end too, its waits included.
    if op.get_bind().dialect.name == "postgresql":
        took = "EXTRACT(EPOCH FROM finished_at - started_at)"
    else:
        took = "(julianday(finished_at) - julianday(started_at)) * 86400.0"
    op.execute(
        f"UPDATE runs SET trained_seconds = {took} WHERE status = 'finished' AND attempts = 1"
        " AND run_dir IS NOT NULL AND started_at IS NOT NULL AND finished_at > started_at"
    )


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("trained_seconds")
