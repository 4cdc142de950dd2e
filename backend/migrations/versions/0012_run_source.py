"""Runs trained elsewhere: where a run comes from (``source``: worker, client, tensorboard,
soundspaces) and the key that finds it again (``external_id``: a client's run key, an imported
folder's), so a re-sync or a re-import lands on the same run. Their episodes may lack what our
simulator always measures (SNA, geodesic distance, ...): those columns take null.

Revision ID: 0012
Revises: 0011
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None

# Measured by our simulator for every episode; a run trained elsewhere may not have them.
OPTIONAL = {
    "sna": sa.Float,
    "softspl": sa.Float,
    "num_steps": sa.Integer,
    "num_action": sa.Integer,
    "geodesic_distance": sa.Float,
    "distance_to_goal": sa.Float,
}


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(
            sa.Column("source", sa.String(16), nullable=False, server_default="worker")
        )
        batch.add_column(sa.Column("external_id", sa.String(64), nullable=True))
        batch.create_index("ix_runs_source", ["source"])
        batch.create_index("ix_runs_external_id", ["external_id"], unique=True)
    with op.batch_alter_table("episodes") as batch:
        for name, kind in OPTIONAL.items():
            batch.alter_column(name, existing_type=kind(), nullable=True)
    op.create_table(
        "floor_plans",
        sa.Column(
            "run_id", sa.Integer, sa.ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True
        ),  # fmt: skip
        sa.Column("scene_id", sa.String(200), primary_key=True),
        sa.Column("plan", sa.JSON, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("floor_plans")
    with op.batch_alter_table("episodes") as batch:
        for name, kind in OPTIONAL.items():
            batch.alter_column(name, existing_type=kind(), nullable=False)
    with op.batch_alter_table("runs") as batch:
        batch.drop_index("ix_runs_external_id")
        batch.drop_index("ix_runs_source")
        batch.drop_column("external_id")
        batch.drop_column("source")
