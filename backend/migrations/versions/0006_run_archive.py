"""Runs: archived (hidden from lists, kept with everything they logged).

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("archived_at", sa.DateTime))
    op.create_index("ix_runs_archived_at", "runs", ["archived_at"])


def downgrade() -> None:
    op.drop_index("ix_runs_archived_at", "runs")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("archived_at")
