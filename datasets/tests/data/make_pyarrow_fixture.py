#!/usr/bin/env python3
"""Writes pyarrow_fixture.parquet: a tiny library written by pyarrow alone, the way another
tool would write one following datasets/FORMAT.md (int64 ids as pyarrow infers them, default
list field names, snappy compression, columns in another order, an unknown extra column and
no memmo_checksum). Read by datasets/tests/format.rs::reads_pyarrow_written_file.

    .venv/bin/python datasets/tests/data/make_pyarrow_fixture.py
"""
import json
import os

import pyarrow as pa
import pyarrow.parquet as pq

T, NX, NU = 5, 4, 2


def xs(k):
    return [[float(k + t), 1.0, 2.0, 3.0] for t in range(T + 1)]


def us():
    return [[float(t), -float(t)] for t in range(T)]


ok = [True, False, True, False]
status = ["ok", "dense_invalid:collision@37", "ok", "goal_in_collision"]
table = pa.table({
    "status": status,
    "id": list(range(4)),
    "theta": [[0.1 * k, 0.2] for k in range(4)],
    "x0": [[0.0, 1.0, 2.0, 3.0]] * 4,
    "xs": [xs(k) if ok[k] else None for k in range(4)],
    "us": [us() if ok[k] else None for k in range(4)],
    "cost": pa.array([None, None, None, None], type=pa.float64()),
    "planner_time_s": [0.01, 0.5, 0.02, None],
    "tree_nodes": [10, None, 42, None],
    "path_length": [1.5, None, 2.5, None],
    "min_clearance": [0.02, None, 0.03, None],
    "worker": [0, 1, 0, 1],
})
meta = {
    "memmo_format": "1", "model": "toy-pendulum", "model_hash": "none", "ocp": "avoid",
    "ocp_params": {"w_collision": 10000.0}, "dt": 0.01, "T": T, "nx": NX, "nu": NU, "theta_dim": 2,
    "obstacle": {"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0},
    "generator": {"name": "make_pyarrow_fixture.py", "version": "1"}, "seed": 3,
    "created_utc": "2026-12-13T00:00:00Z", "note": {"written_by": "pyarrow"},
}
table = table.replace_schema_metadata({k: json.dumps(v) for k, v in meta.items()})
pq.write_table(table, os.path.join(os.path.dirname(os.path.abspath(__file__)), "pyarrow_fixture.parquet"))
