"""Run health: a running run's ``stalled_at`` (when it last moved, set while it is stalled:
backend/stalls.py), and the ``notifications`` table, one row per event (a run or sweep that
finished, failed or stalled), unique by (subject, subject id, event, occurrence) so that an
event is recorded, and delivered, once however many workers see it (backend/notices.py).

Revision ID: 0013
Revises: 0012
"""

import sqlalchemy as sa
from alembic import op

revision = "0013"
down_revision = "0012"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("stalled_at", sa.DateTime, nullable=True))
    op.create_table(
        "notifications",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("subject", sa.String(8), nullable=False),
        sa.Column("subject_id", sa.Integer, nullable=False),
        sa.Column("event", sa.String(16), nullable=False),
        sa.Column("occurrence", sa.BigInteger, nullable=False),
        sa.Column("payload", sa.JSON, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
        sa.Column("tries", sa.Integer, nullable=False, server_default="0"),
        sa.Column("next_at", sa.DateTime, nullable=False),
        sa.Column("claimed_by", sa.String(200), nullable=True),
        sa.Column("claimed_at", sa.DateTime, nullable=True),
        sa.Column("done", sa.JSON, nullable=False),
        sa.Column("delivered_at", sa.DateTime, nullable=True),
        sa.Column("given_up_at", sa.DateTime, nullable=True),
        sa.Column("error", sa.Text, nullable=True),
        sa.UniqueConstraint("subject", "subject_id", "event", "occurrence", name="uq_notification"),
        sqlite_autoincrement=True,  # ids are stream cursors: never reused
    )
    op.create_index("ix_notifications_pending", "notifications", ["delivered_at", "given_up_at"])


def downgrade() -> None:
    op.drop_index("ix_notifications_pending", "notifications")
    op.drop_table("notifications")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("stalled_at")
