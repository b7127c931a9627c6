"""Stream chunks hold their samples as one binary block with its sequence range, not JSON rows.

Each ``stream_chunk`` gets ``block`` (the five sample columns as little-endian arrays, the
layout of ``forceskill.instrument.sample_block``) and ``last_seq``; existing JSON rows are
converted, then ``samples`` is dropped. The layout is written out here (not imported), so this
migration keeps meaning what it meant when the code moves on.

Revision ID: 0018
Revises: 0017
"""

import json
import struct

import numpy as np
import sqlalchemy as sa
from alembic import op

revision = "0018"
down_revision = "0017"
branch_labels = None
depends_on = None

DTYPES = ("<i4", "<i8", "<i4", "<i4", "u1")
NO_TIME = -1


def _encode(rows: list[list[int | None]]) -> bytes:
    columns = list(zip(*rows, strict=True))
    columns[1] = tuple(NO_TIME if t is None else t for t in columns[1])
    parts = [struct.pack("<4sI", b"FSB1", len(rows))]
    parts += [np.asarray(c, dtype=d).tobytes() for c, d in zip(columns, DTYPES, strict=True)]
    return b"".join(parts)


def _decode(block: bytes) -> list[list[int | None]]:
    (n,) = struct.unpack_from("<I", block, 4)
    columns, offset = [], 8
    for dtype in DTYPES:
        columns.append(np.frombuffer(block, dtype, n, offset).tolist())
        offset += n * np.dtype(dtype).itemsize
    columns[1] = [None if t == NO_TIME else t for t in columns[1]]
    return [list(row) for row in zip(*columns, strict=True)]


def _loaded(value: object) -> dict:
    return json.loads(value) if isinstance(value, str | bytes) else value  # type: ignore[return-value]


def upgrade() -> None:
    with op.batch_alter_table("stream_chunk", schema=None) as batch_op:
        batch_op.add_column(sa.Column("block", sa.LargeBinary(), nullable=True))
        batch_op.add_column(sa.Column("last_seq", sa.Integer(), nullable=True))
    bind = op.get_bind()
    chunks = sa.table(
        "stream_chunk",
        sa.column("id", sa.Integer),
        sa.column("samples", sa.JSON),
        sa.column("block", sa.LargeBinary),
        sa.column("last_seq", sa.Integer),
    )
    for chunk_id, samples in bind.execute(sa.select(chunks.c.id, chunks.c.samples)).all():
        rows = _loaded(samples)["rows"]
        bind.execute(
            chunks.update()
            .where(chunks.c.id == chunk_id)
            .values(block=_encode(rows), last_seq=rows[-1][0])
        )
    with op.batch_alter_table("stream_chunk", schema=None) as batch_op:
        batch_op.alter_column("block", existing_type=sa.LargeBinary(), nullable=False)
        batch_op.alter_column("last_seq", existing_type=sa.Integer(), nullable=False)
        batch_op.drop_column("samples")


def downgrade() -> None:
    with op.batch_alter_table("stream_chunk", schema=None) as batch_op:
        batch_op.add_column(sa.Column("samples", sa.JSON(), nullable=True))
    bind = op.get_bind()
    chunks = sa.table(
        "stream_chunk",
        sa.column("id", sa.Integer),
        sa.column("samples", sa.JSON),
        sa.column("block", sa.LargeBinary),
    )
    columns = ["seq", "t_us", "active", "reference", "errors"]
    for chunk_id, block in bind.execute(sa.select(chunks.c.id, chunks.c.block)).all():
        rows = _decode(bytes(block))
        bind.execute(
            chunks.update()
            .where(chunks.c.id == chunk_id)
            .values(samples={"columns": columns, "rows": rows})
        )
    with op.batch_alter_table("stream_chunk", schema=None) as batch_op:
        batch_op.alter_column("samples", existing_type=sa.JSON(), nullable=False)
        batch_op.drop_column("last_seq")
        batch_op.drop_column("block")
