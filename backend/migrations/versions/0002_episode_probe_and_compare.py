"""Episodes: which modality a probe blanked, and an index to find an episode across runs.

The modality probe (evaluate a checkpoint with audio or vision blanked) stores its episodes
next to the normal ones; comparing CRFN and the baseline on the same episode looks episodes up
by (split, sounds, episode_id) over many runs.

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.add_column(sa.Column("blank", sa.String(16)))
    op.create_index("ix_episodes_compare", "episodes", ["split", "sounds", "episode_id"])


def downgrade() -> None:
    op.drop_index("ix_episodes_compare", "episodes")
    with op.batch_alter_table("episodes") as batch:
        batch.drop_column("blank")
