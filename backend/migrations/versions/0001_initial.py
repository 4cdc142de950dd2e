"""The initial schema: sweeps, runs, metric points, episodes, checkpoints.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "sweeps",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("preset", sa.String(100)),
        sa.Column("base_config", sa.JSON, nullable=False),
        sa.Column("grid", sa.JSON, nullable=False),
        sa.Column("seeds", sa.Integer, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
    )
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("preset", sa.String(100)),
        sa.Column("sweep_id", sa.Integer, sa.ForeignKey("sweeps.id")),
        sa.Column("config", sa.JSON, nullable=False),
        sa.Column("seed", sa.Integer, nullable=False),
        sa.Column("fusion", sa.String(32), nullable=False),
        sa.Column("dataset", sa.String(300), nullable=False),
        sa.Column("sounds", sa.String(16), nullable=False),
        sa.Column("tags", sa.JSON, nullable=False),
        sa.Column("notes", sa.Text, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
        sa.Column("started_at", sa.DateTime),
        sa.Column("finished_at", sa.DateTime),
        sa.Column("heartbeat_at", sa.DateTime),
        sa.Column("worker_id", sa.String(200)),
        sa.Column("cancel_requested", sa.Boolean, nullable=False),
        sa.Column("attempts", sa.Integer, nullable=False),
        sa.Column("progress", sa.Float, nullable=False),
        sa.Column("update", sa.Integer, nullable=False),
        sa.Column("env_steps", sa.Integer, nullable=False),
        sa.Column("fps", sa.Float),
        sa.Column("error", sa.Text),
        sa.Column("run_dir", sa.String(1000)),
        sa.Column("recording_path", sa.String(1000)),
        sa.Column("best_val_spl", sa.Float),
        sa.Column("best_val_sr", sa.Float),
        sa.Column("best_val_sna", sa.Float),
    )
    op.create_index("ix_runs_status", "runs", ["status"])
    op.create_index("ix_runs_preset", "runs", ["preset"])
    op.create_index("ix_runs_sweep_id", "runs", ["sweep_id"])
    op.create_index("ix_runs_fusion", "runs", ["fusion"])
    op.create_table(
        "metric_points",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "run_id", sa.Integer, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("key", sa.String(100), nullable=False),
        sa.Column("update", sa.Integer, nullable=False),
        sa.Column("env_steps", sa.Integer, nullable=False),
        sa.Column("value", sa.Float, nullable=False),
        sa.Column("wall_time", sa.Float, nullable=False),
    )
    op.create_index("ix_metric_points_series", "metric_points", ["run_id", "key", "update"])
    op.create_table(
        "episodes",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "run_id", sa.Integer, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("kind", sa.String(8), nullable=False),
        sa.Column("update", sa.Integer, nullable=False),
        sa.Column("env_steps", sa.Integer, nullable=False),
        sa.Column("checkpoint_update", sa.Integer),
        sa.Column("split", sa.String(8), nullable=False),
        sa.Column("sounds", sa.String(16), nullable=False),
        sa.Column("episode_id", sa.String(64), nullable=False),
        sa.Column("scene_id", sa.String(200), nullable=False),
        sa.Column("sound", sa.String(200), nullable=False),
        sa.Column("success", sa.Float, nullable=False),
        sa.Column("spl", sa.Float, nullable=False),
        sa.Column("sna", sa.Float, nullable=False),
        sa.Column("softspl", sa.Float, nullable=False),
        sa.Column("num_steps", sa.Integer, nullable=False),
        sa.Column("num_action", sa.Integer, nullable=False),
        sa.Column("geodesic_distance", sa.Float, nullable=False),
        sa.Column("distance_to_goal", sa.Float, nullable=False),
        sa.Column("trajectory", sa.JSON, nullable=False),
        sa.Column("shortest_path", sa.JSON, nullable=False),
    )
    op.create_index("ix_episodes_run_checkpoint", "episodes", ["run_id", "checkpoint_update"])
    op.create_table(
        "checkpoints",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column(
            "run_id", sa.Integer, sa.ForeignKey("runs.id", ondelete="CASCADE"), nullable=False
        ),
        sa.Column("update", sa.Integer, nullable=False),
        sa.Column("env_steps", sa.Integer, nullable=False),
        sa.Column("path", sa.String(1000), nullable=False),
        sa.Column("metrics", sa.JSON, nullable=False),
        sa.Column("created_at", sa.DateTime, nullable=False),
    )
    op.create_index("ix_checkpoints_run_update", "checkpoints", ["run_id", "update"])


def downgrade() -> None:
    for table in ("checkpoints", "episodes", "metric_points", "runs", "sweeps"):
        op.drop_table(table)
