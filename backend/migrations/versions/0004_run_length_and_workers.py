"""Run lengths as columns, a table of live workers, and per-64-update metric rollups.

The run list shows progress and an ETA for up to 1,000 runs; reading them from each run's
config JSON cost more than the query itself. Workers now record a heartbeat of their own, so
the dashboard can say "no worker is running" before any run is queued. Rollups (rollups.py)
let a million-point series be downsampled without reading a million rows.

Revision ID: 0004
Revises: 0003
"""

import json

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("num_updates", sa.Integer, nullable=False, server_default="0"))
        batch.add_column(
            sa.Column("frames_per_update", sa.Integer, nullable=False, server_default="0")
        )
    conn = op.get_bind()
    runs = sa.table(
        "runs",
        sa.column("id", sa.Integer),
        sa.column("config", sa.JSON),
        sa.column("num_updates", sa.Integer),
        sa.column("frames_per_update", sa.Integer),
    )
    for run_id, config in conn.execute(sa.select(runs.c.id, runs.c.config)).all():
        config = json.loads(config) if isinstance(config, str) else config
        conn.execute(
            runs.update()
            .where(runs.c.id == run_id)
            .values(
                num_updates=int(config.get("num_updates", 0)),
                frames_per_update=int(config.get("num_envs", 1))
                * int(config.get("rollout_steps", 1)),
            )
        )
    op.create_table(
        "workers",
        sa.Column("id", sa.String(200), primary_key=True),
        sa.Column("host", sa.String(200), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("max_parallel", sa.Integer, nullable=False),
        sa.Column("executor", sa.String(16), nullable=False),
        sa.Column("started_at", sa.DateTime, nullable=False),
        sa.Column("heartbeat_at", sa.DateTime, nullable=False),
    )

    op.create_table(
        "metric_rollups",
        sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id", ondelete="CASCADE"),
                  primary_key=True),
        sa.Column("key", sa.String(100), primary_key=True),
        sa.Column("level", sa.Integer, primary_key=True),
        sa.Column("bucket", sa.Integer, primary_key=True),
        *(sa.Column(c, sa.Integer, nullable=False) for c in ("upd_lo", "upd_hi", "env_lo",
                                                           "env_hi")),
        *(sa.Column(c, sa.Float, nullable=False) for c in ("vmin", "vmax", "vsum")),
        sa.Column("n", sa.Integer, nullable=False),
    )  # fmt: skip
    for level in (64, 1024):  # rollups.LEVELS when this was written
        op.execute(
            "INSERT INTO metric_rollups (run_id, key, level, bucket, upd_lo, upd_hi, env_lo,"
            f' env_hi, vmin, vmax, vsum, n) SELECT run_id, key, {level}, "update" / {level},'
            ' min("update"), max("update"), min(env_steps), max(env_steps), min(value),'
            " max(value), sum(value), count(*) FROM metric_points"
            f' GROUP BY run_id, key, "update" / {level}'
        )


def downgrade() -> None:
    op.drop_table("metric_rollups")
    op.drop_table("workers")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("frames_per_update")
        batch.drop_column("num_updates")
