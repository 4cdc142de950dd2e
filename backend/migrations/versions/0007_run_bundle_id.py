"""Runs: the bundle id of a run imported from a result bundle (backend/bundles.py).

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("bundle_id", sa.String(32)))
    op.create_index("ix_runs_bundle_id", "runs", ["bundle_id"], unique=True)


def downgrade() -> None:
    op.drop_index("ix_runs_bundle_id", "runs")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("bundle_id")
