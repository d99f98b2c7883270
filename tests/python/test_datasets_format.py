"""The memmo trajectory-library format (datasets/FORMAT.md) seen from Python, without memmo.

* A library written by the Rust crate (`cargo run -p memmo-datasets --example write_fixture`)
  reads back in pyarrow (and pandas / polars when installed) with the documented types,
  shapes, nulls and JSON metadata.
* Libraries written by pyarrow alone, following the documented schema, are read (or rejected
  with a clear error) by the Rust reader (`write_fixture --read PATH` prints a JSON summary).
"""

import json
import os
import shutil
import subprocess

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NX, NU, T, THETA_DIM, N = 12, 6, 100, 3, 10
REQUIRED = ["memmo_format", "model", "model_hash", "ocp", "ocp_params", "dt", "T", "nx", "nu", "theta_dim",
            "obstacle", "generator", "seed", "created_utc"]


@pytest.fixture(scope="module")
def tool():
    """Path of the write_fixture example binary (built once, release). Selected from the
    workspace as `cargo test --workspace --release --exclude memmo-python` builds it, so that
    the features match and the test command's build is reused (`-p memmo-datasets` alone
    resolves other features and compiled arrow and parquet again: 393 s of CI)."""
    if shutil.which("cargo") is None:
        pytest.skip("cargo not available")
    out = subprocess.run(
        ["cargo", "build", "--release", "-q", "--workspace", "--exclude", "memmo-python", "--example", "write_fixture",
         "--message-format=json"],
        cwd=ROOT, check=True, capture_output=True, text=True, timeout=1800)
    exe = None
    for line in out.stdout.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg.get("target", {}).get("name") == "write_fixture":
            exe = msg.get("executable") or exe
    assert exe and os.path.exists(exe), "write_fixture executable not found"
    return exe


@pytest.fixture(scope="module")
def rust_file(tool, tmp_path_factory):
    path = str(tmp_path_factory.mktemp("rust") / "fixture.parquet")
    out = subprocess.run([tool, path], check=True, capture_output=True, text=True, timeout=120)
    summary = json.loads(out.stdout)
    assert summary["rows"] == N and summary["row_groups"] == 2
    assert not os.path.exists(path + ".tmp")
    return path


def is_ok(k):
    return k % 3 != 1


def expected_xs(k):
    return np.array([[k + 0.01 * t + 0.0001 * j for j in range(NX)] for t in range(T + 1)])


def expected_us(k):
    return np.array([[-k + 0.5 * t + j for j in range(NU)] for t in range(T)])


def test_schema_types(rust_file):
    s = pq.read_schema(rust_file)
    assert s.names == ["id", "theta", "x0", "xs", "us", "cost", "status", "planner_time_s", "tree_nodes",
                       "path_length", "min_clearance", "opt_status", "xs_opt", "us_opt", "cost_opt",
                       "opt_iterations", "opt_time_s", "opt_min_clearance"]
    f64, l1 = pa.float64(), pa.list_(pa.float64())
    want = {"id": pa.uint64(), "theta": l1, "x0": l1, "xs": pa.list_(l1), "us": pa.list_(l1), "cost": f64,
            "status": pa.string(), "planner_time_s": f64, "tree_nodes": pa.uint64(), "path_length": f64,
            "min_clearance": f64, "opt_status": pa.string(), "xs_opt": pa.list_(l1), "us_opt": pa.list_(l1),
            "cost_opt": f64, "opt_iterations": pa.uint64(), "opt_time_s": f64, "opt_min_clearance": f64}
    for name, t in want.items():
        assert s.field(name).type == t, (name, s.field(name).type)
    for name in ("id", "theta", "x0", "status"):
        assert not s.field(name).nullable, name
    for name in ("xs", "us", "cost", "planner_time_s", "tree_nodes", "path_length", "min_clearance"):
        assert s.field(name).nullable, name
    pf = pq.ParquetFile(rust_file)
    assert pf.num_row_groups == 2
    assert pf.metadata.row_group(0).column(3).compression == "ZSTD"


def test_values_shapes_and_nulls(rust_file):
    t = pq.read_table(rust_file)
    assert t.num_rows == N
    rows = t.to_pylist()
    assert [r["id"] for r in rows] == list(range(N))
    for k, r in enumerate(rows):
        assert r["theta"] == pytest.approx([0.55 + 0.01 * k, 0.05 + 0.02 * k, -0.25 + 0.03 * k], abs=0, rel=1e-15)
        assert np.array_equal(np.array(r["x0"]), expected_xs(k)[0])
        assert r["planner_time_s"] == pytest.approx(0.001 * k, abs=0, rel=1e-15)
        if is_ok(k):
            assert r["status"] == "ok"
            xs, us = np.array(r["xs"]), np.array(r["us"])
            assert xs.shape == (T + 1, NX) and us.shape == (T, NU)
            assert np.array_equal(xs, expected_xs(k)) and np.array_equal(us, expected_us(k))
            assert r["cost"] == (1.5 * k if k % 2 == 0 else None)
            assert (r["tree_nodes"], r["min_clearance"]) == (100 + k, 0.02)
            assert r["path_length"] == pytest.approx(1.0 + 0.1 * k, abs=0, rel=1e-15)
        else:
            assert r["status"] != "ok" and r["status"]
            assert r["xs"] is None and r["us"] is None and r["cost"] is None
            assert r["tree_nodes"] is None and r["path_length"] is None
    assert {r["status"] for r in rows if not is_ok(r["id"])} == {"ik_failed", "plan_timeout", "dense_invalid:collision@37"}
    assert t.column("xs").null_count == 3 and t.column("us").null_count == 3


def test_flat_numpy_view(rust_file):
    """The vectorised way to get (n_ok, T+1, nx) arrays, as documented in FORMAT.md."""
    t = pq.read_table(rust_file)
    ok = t.filter(pc.equal(t["status"], "ok"))
    xs = ok["xs"].combine_chunks().flatten().flatten().to_numpy().reshape(ok.num_rows, T + 1, NX)
    us = ok["us"].combine_chunks().flatten().flatten().to_numpy().reshape(ok.num_rows, T, NU)
    ids = ok["id"].to_numpy()
    assert xs.dtype == np.float64 and ids.dtype == np.uint64
    for i, k in enumerate(ids):
        assert np.array_equal(xs[i], expected_xs(int(k))) and np.array_equal(us[i], expected_us(int(k)))


def test_metadata_is_json(rust_file):
    md = {k.decode(): v.decode() for k, v in pq.read_metadata(rust_file).metadata.items()}
    for key in REQUIRED:
        assert key in md, key
    meta = {k: json.loads(v) for k, v in md.items() if k != "ARROW:schema"}
    assert meta["memmo_format"] == "1"
    assert (meta["model"], meta["model_hash"], meta["ocp"]) == ("talos-arm6", "fixture-hash", "avoid")
    assert meta["ocp_params"] == {"w_collision": 10000.0, "d_min": 0.15, "w_hand": [5.0, 50.0]}
    assert (meta["dt"], meta["T"], meta["nx"], meta["nu"], meta["theta_dim"]) == (0.01, T, NX, NU, THETA_DIM)
    assert meta["obstacle"] == {"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0}
    assert meta["generator"]["name"] == "memmo-datasets" and meta["generator"]["version"]
    assert meta["seed"] == 42
    assert len(meta["created_utc"]) == 20 and meta["created_utc"].endswith("Z")
    assert meta["fixture"] is True and meta["n"] == 10
    assert meta["memmo_checksum"].startswith("fnv1a64:")
    # The same keys are on the Arrow schema (pq.read_table(...).schema.metadata).
    schema_md = {k.decode() for k in pq.read_schema(rust_file).metadata}
    assert set(REQUIRED) <= schema_md


def test_pandas(rust_file):
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(rust_file)
    assert len(df) == N
    assert str(df["id"].dtype) == "uint64" and str(df["cost"].dtype) == "float64"
    ok = df[df["status"] == "ok"]
    xs = np.stack([np.stack(v) for v in ok["xs"]])
    assert xs.shape == (len(ok), T + 1, NX)
    assert df.loc[df["status"] != "ok", "xs"].isna().all()


def test_polars(rust_file):
    pl = pytest.importorskip("polars")
    df = pl.read_parquet(rust_file)
    assert df.height == N and df["id"].dtype == pl.UInt64
    assert df.filter(pl.col("status") != "ok")["xs"].null_count() == 3


# ---------------------------------------------------------------------------- pyarrow -> Rust
def pyarrow_library(path, *, nan_in_ok=False, drop_meta=None, ids_type=pa.uint64(), compression="zstd",
                    status_ok_without_xs=False):
    """A 6-task library (nx 4, nu 2, T 5, theta_dim 2) written by pyarrow per FORMAT.md."""
    nx, nu, t_ = 4, 2, 5
    ok = [True, False, True, True, False, True]
    status = ["ok", "ik_failed", "ok", "ok", "plan_timeout", "ok"]
    if status_ok_without_xs:
        status[1] = "ok"
    xs = [[[float(k + s), 0.5, 0.25, -1.0] for s in range(t_ + 1)] if ok[k] else None for k in range(6)]
    us = [[[float(s), float(k)] for s in range(t_)] if ok[k] else None for k in range(6)]
    if nan_in_ok:
        xs[3][2][1] = float("nan")
    f64, l1 = pa.float64(), pa.list_(pa.float64())
    order = [5, 0, 3, 1, 4, 2]  # rows not sorted by id
    pick = lambda v: [v[k] for k in order]  # noqa: E731
    table = pa.table({
        "id": pa.array(order, type=ids_type),
        "theta": pa.array(pick([[0.1 * k, -0.1 * k] for k in range(6)]), type=l1),
        "x0": pa.array([[0.0, 0.5, 0.25, -1.0]] * 6, type=l1),
        "xs": pa.array(pick(xs), type=pa.list_(l1)),
        "us": pa.array(pick(us), type=pa.list_(l1)),
        "cost": pa.array(pick([1.0 * k if ok[k] else None for k in range(6)]), type=f64),
        "status": pa.array(pick(status), type=pa.string()),
        "planner_time_s": pa.array(pick([0.1] * 6), type=f64),
        "tree_nodes": pa.array(pick([10 * k if ok[k] else None for k in range(6)]), type=pa.uint64()),
        "path_length": pa.array(pick([1.0 if ok[k] else None for k in range(6)]), type=f64),
        "min_clearance": pa.array(pick([0.05 if ok[k] else None for k in range(6)]), type=f64),
    })
    meta = {"memmo_format": "1", "model": "toy", "model_hash": "h", "ocp": "avoid", "ocp_params": {},
            "dt": 0.02, "T": t_, "nx": nx, "nu": nu, "theta_dim": 2,
            "obstacle": {"type": "pole", "x": 0.6, "y": 0.3, "radius": 0.02, "length": 2.0},
            "generator": {"name": "pytest", "version": pa.__version__}, "seed": 1,
            "created_utc": "2026-12-13T00:00:00Z", "extra_key": [1, 2, 3]}
    if drop_meta:
        meta.pop(drop_meta)
    table = table.replace_schema_metadata({k: json.dumps(v) for k, v in meta.items()})
    pq.write_table(table, path, compression=compression)
    return path


def rust_read(tool, path):
    out = subprocess.run([tool, "--read", str(path)], capture_output=True, text=True, timeout=120)
    return out.returncode, json.loads(out.stdout)


@pytest.mark.parametrize("compression", ["zstd", "snappy", "none"])
@pytest.mark.parametrize("ids_type", [pa.uint64(), pa.int64()])
def test_rust_reads_pyarrow_library(tool, tmp_path, compression, ids_type):
    code, s = rust_read(tool, pyarrow_library(str(tmp_path / "lib.parquet"), compression=compression,
                                              ids_type=ids_type))
    assert code == 0, s
    assert (s["rows"], s["n_ok"]) == (6, 4)
    m = s["meta"]
    assert (m["model"], m["dt"], m["T"], m["nx"], m["nu"], m["theta_dim"]) == ("toy", 0.02, 5, 4, 2, 2)
    assert m["extra"]["extra_key"] == "[1, 2, 3]"
    recs = {r["id"]: r for r in s["records"]}
    assert [r["id"] for r in s["records"]] == [5, 0, 3, 1, 4, 2], "file order is kept"
    assert recs[3]["xs_shape"] == [6, 4] and recs[3]["us_shape"] == [5, 2]
    assert recs[3]["xs_last"] == [8.0, 0.5, 0.25, -1.0]
    assert recs[1]["status"] == "ik_failed" and recs[1]["xs_shape"] is None
    assert recs[5]["tree_nodes"] == 50 and recs[4]["tree_nodes"] is None
    assert recs[2]["theta"] == [0.2, -0.2]


@pytest.mark.parametrize("case, message", [
    ({"nan_in_ok": True}, "task id 3: xs[2][1] = NaN is not finite"),
    ({"drop_meta": "nx"}, "missing metadata key `nx`"),
    ({"status_ok_without_xs": True}, "task id 1: status \"ok\" but xs or us is null"),
])
def test_rust_rejects_invalid_pyarrow_library(tool, tmp_path, case, message):
    code, s = rust_read(tool, pyarrow_library(str(tmp_path / "bad.parquet"), **case))
    assert code == 2 and message in s["error"], s


def test_rust_rejects_truncated_file(tool, rust_file, tmp_path):
    data = open(rust_file, "rb").read()
    bad = tmp_path / "cut.parquet"
    bad.write_bytes(data[: len(data) // 2])
    code, s = rust_read(tool, bad)
    assert code == 2 and "not a readable Parquet trajectory library" in s["error"], s


# ---------------------------------------------------------------------------- baseline files
def baseline_like(path):
    """A file laid out exactly as py_library_baseline.py's write_parquet writes one (arm6)."""
    rng = np.random.default_rng(0)
    n = 5
    thetas = rng.uniform([0.55, 0.05, -0.25], [0.75, 0.55, 0.25], (n, 3))
    x0 = np.zeros(NX)
    rows = []
    for i in range(n):
        if i == 2:
            rows.append(dict(status="goal_in_collision", planner_time_s=0.0, path_length=None, min_clearance=None))
        else:
            rows.append(dict(status="ok", planner_time_s=0.01, path_length=2.3, min_clearance=0.026,
                             xs=rng.normal(size=(T + 1, NX)), us=rng.normal(size=(T, NU))))

    def nested(key):
        return [r[key].tolist() if key in r else None for r in rows]

    f64, l1 = pa.float64(), pa.list_(pa.float64())
    table = pa.table({
        "theta": pa.array([t.tolist() for t in thetas], type=l1),
        "x0": pa.array([x0.tolist()] * n, type=l1),
        "xs": pa.array(nested("xs"), type=pa.list_(l1)),
        "us": pa.array(nested("us"), type=pa.list_(l1)),
        "status": pa.array([r["status"] for r in rows], type=pa.string()),
        "planner_time_s": pa.array([r["planner_time_s"] for r in rows], type=f64),
        "path_length": pa.array([r["path_length"] for r in rows], type=f64),
        "min_clearance": pa.array([r["min_clearance"] for r in rows], type=f64),
    })
    meta = dict(model="talos-arm6", dt=0.01, T=T, nx=NX, nu=NU,
                pole=dict(x=0.6, y=0.3, z=0.0, radius=0.02, length=2.0, axis="z", frame="base (half-sitting)"),
                seed=0, n=n, planner="RRTConnect", validity_resolution=0.005, delta=None, n_ok=4,
                created_utc="2026-12-13T03:20:00+00:00", versions=dict(pyarrow=pa.__version__))
    pq.write_table(table.replace_schema_metadata({k: json.dumps(v) for k, v in meta.items()}), path)
    return rows


def format_md_upgrade():
    """The `upgrade_baseline` snippet of datasets/FORMAT.md, executed as documented."""
    text = open(os.path.join(ROOT, "datasets", "FORMAT.md")).read()
    start = text.index("import json, pyarrow as pa, pyarrow.parquet as pq\n\ndef upgrade_baseline")
    code = text[start:text.index("```", start)]
    ns = {}
    exec(code, ns)
    return ns["upgrade_baseline"]


def test_baseline_file_upgrades_to_the_format(tool, tmp_path):
    src, dst = str(tmp_path / "baseline.parquet"), str(tmp_path / "upgraded.parquet")
    rows = baseline_like(src)
    code, s = rust_read(tool, src)
    assert code == 2 and "missing metadata key `memmo_format`" in s["error"], s
    format_md_upgrade()(src, dst)
    code, s = rust_read(tool, dst)
    assert code == 0, s
    assert (s["rows"], s["n_ok"]) == (5, 4)
    assert s["meta"]["obstacle"]["type"] == "pole" and s["meta"]["extra"]["n_ok"] == "4"
    for r, want in zip(s["records"], rows):
        assert r["status"] == want["status"]
        if want["status"] == "ok":
            assert r["xs_shape"] == [T + 1, NX] and r["xs_last"] == want["xs"][-1].tolist()
