"""Episodes: the evaluation draw they belong to and what a modality probe put in the blank.

An evaluation now plays the fixed episodes k times (draw k samples actions with seed + k), and
the final result of a run is the mean over its draws; the modality probe replaces an input by
another episode's observation ("shuffle"), the split's mean ("mean") or zeros ("zero"). Earlier
rows are draw 0; earlier probes blanked with zeros.

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.add_column(sa.Column("draw", sa.Integer, nullable=False, server_default="0"))
        batch.add_column(sa.Column("blank_mode", sa.String(16)))
    op.execute("UPDATE episodes SET blank_mode = 'zero' WHERE blank IS NOT NULL")


def downgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("blank_mode")
        batch.drop_column("draw")
