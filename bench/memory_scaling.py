"""How the memory scales with its library (issue 14 section 3), a benchmark, not a test:

* K-D lookup time against library size N (1e3 .. 1e6) for 3-D and 5-D keys: `memmo.TaskIndex`
  (the memory's kiddo tree) over synthetic keys uniform in the unit cube, the time of one
  `nearest` call from Python, and the same less the binding (the call on a 1-key index), with
  scipy's `cKDTree.query` of one point beside it;
* the memory file's size and `memmo.Memory.open` time against N: libraries of N trajectories
  made from a real one (its successful rows repeated under synthetic task keys uniform in the
  target box; other tools' files carry no checksum, so none is written), and the Rust-side
  lookup time of `Memory.query` at each N.

Writes a JSON (default target/bench/memory_scaling.json); `--png` draws the figure with the
wb22 rate of bench/memory_bench.py's JSON (query + 2 refinements against cKDTree + Crocoddyl
without the collision term) when it is given `--rates`.
"""

import argparse
import json
import os
import time

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from scipy.spatial import cKDTree

import memmo

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BOX_LO = np.array([0.55, 0.05, -0.25])
BOX_HI = np.array([0.75, 0.55, 0.25])


def per_call(f, queries, reps=3):
    """Median over `reps` passes of the mean time of one call over `queries`."""
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        for q in queries:
            f(q)
        ts.append((time.perf_counter() - t) / len(queries))
    return float(np.median(ts))


def kd_scaling(sizes, dims, n_queries, seed):
    rng = np.random.default_rng(seed)
    rows = []
    for dim in dims:
        one = memmo.TaskIndex(rng.random((1, dim)))
        qs = [list(q) for q in rng.random((n_queries, dim))]
        t_bind = per_call(one.nearest, qs)
        for n in sizes:
            keys = rng.random((n, dim))
            t = time.perf_counter()
            idx = memmo.TaskIndex(keys)
            t_build = time.perf_counter() - t
            t_call = per_call(idx.nearest, qs)
            tree = cKDTree(keys)
            t_ckd = per_call(tree.query, qs)
            # the answers agree (a wrong tree would be fast too)
            for q in qs[:20]:
                i, d = idx.nearest(q)
                dc, ic = tree.query(q)
                assert abs(d - dc) <= 1e-12 * max(1.0, dc), (dim, n, d, dc)
            rows.append(dict(dim=dim, n=n, build_s=t_build, call_us=t_call * 1e6, binding_us=t_bind * 1e6,
                             lookup_us=max(t_call - t_bind, 0.0) * 1e6, ckdtree_call_us=t_ckd * 1e6))
            print(f"   K-D {dim}-D N={n:>8}: nearest {t_call * 1e6:6.2f} us per call ({max(t_call - t_bind, 0) * 1e6:5.2f} us less the binding), "
                  f"build {t_build:.2f} s; cKDTree.query {t_ckd * 1e6:6.1f} us", flush=True)
            del idx, tree, keys
    return rows


def synthetic_library(src, n, out, seed):
    """A library of `n` trajectories: the successful rows of `src` repeated, task keys drawn
    uniformly in the target box, ids 0..n-1."""
    t = pq.read_table(src)
    ok = t.filter(pc.equal(t["status"], "ok"))
    reps = -(-n // ok.num_rows)
    big = pa.concat_tables([ok] * reps).slice(0, n)
    theta = np.random.default_rng(seed).uniform(BOX_LO, BOX_HI, size=(n, 3))
    cols = {name: big[name] for name in big.column_names}
    cols["id"] = pa.array(np.arange(n, dtype=np.uint64), type=big.schema.field("id").type)
    cols["theta"] = pa.array(list(theta), type=big.schema.field("theta").type)
    meta = {k: v for k, v in (t.schema.metadata or {}).items() if k != b"memmo_checksum"}
    for key in (b"n", b"attempts", b"ok"):
        if key in meta:
            meta[key] = str(n).encode()
    table = pa.table([cols[c] for c in big.column_names], schema=big.schema.with_metadata(meta))
    pq.write_table(table, out, compression="zstd", row_group_size=min(n, 10_000))


def file_scaling(src, sizes, tmp, n_queries, seed):
    rng = np.random.default_rng(seed + 1)
    rows = []
    for n in sizes:
        path = os.path.join(tmp, f"scaling-{n}.parquet")
        t = time.perf_counter()
        synthetic_library(src, n, path, seed)
        t_write = time.perf_counter() - t
        size = os.path.getsize(path)
        opens = []
        for _ in range(3 if n <= 10_000 else 1):
            t = time.perf_counter()
            mem = memmo.Memory.open(path)
            opens.append(time.perf_counter() - t)
        assert len(mem) == n, (len(mem), n)
        targets = rng.uniform(BOX_LO, BOX_HI, size=(n_queries, 3))
        look = [mem.query(th, refine_iters=0).timings["lookup_s"] for th in targets]
        rows.append(dict(n=n, file_bytes=size, open_s=float(np.median(opens)), write_s=t_write,
                         query_lookup_us=float(np.median(look)) * 1e6))
        print(f"   memory file N={n:>7}: {size / 1e6:8.1f} MB, Memory.open {np.median(opens):6.2f} s, "
              f"lookup in Memory.query {np.median(look) * 1e6:.1f} us (Rust side)", flush=True)
        del mem
        os.remove(path)
    return rows


def plot(res, rates, path):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    panels = 3 if rates else 2
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.4), constrained_layout=True)
    ax = axes[0]
    for dim, mk in ((3, "o"), (5, "s")):
        r = [x for x in res["kd"] if x["dim"] == dim]
        if not r:
            continue
        n = [x["n"] for x in r]
        ax.loglog(n, [x["call_us"] for x in r], mk + "-", label=f"memmo {dim}-D, one call")
        # below the noise of the binding's own time the difference means nothing: not drawn
        lk = [(x["n"], x["lookup_us"]) for x in r if x["lookup_us"] > 0.1 * x["binding_us"]]
        if lk:
            ax.loglog(*zip(*lk), mk + "--", label=f"memmo {dim}-D, less binding")
        ax.loglog(n, [x["ckdtree_call_us"] for x in r], mk + ":", color="grey", label=f"cKDTree {dim}-D")
    ax.set_xlabel("library size N (synthetic keys)")
    ax.set_ylabel("nearest-neighbour lookup (us)")
    ax.set_title("K-D lookup against N")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    f = res["file"]
    if f:
        n = [x["n"] for x in f]
        ax.loglog(n, [x["file_bytes"] / 1e6 for x in f], "o-", label="file size (MB)")
        ax.loglog(n, [x["open_s"] for x in f], "s-", label="Memory.open (s)")
        ax.legend(fontsize=8)
    ax.set_xlabel("library size N (arm6 trajectories)")
    ax.set_title("memory file size and open time")
    ax.grid(True, which="both", alpha=0.3)
    if rates:
        ax = axes[2]
        names = ["memmo query\n+ 2 refinements", "cKDTree +\nCrocoddyl (C++ costs)"]
        vals = [rates["memmo_hz"], rates["baseline_hz"]]
        ax.bar(names, vals, color=["tab:blue", "tab:grey"])
        ax.set_ylabel("queries per second (one stream)")
        ax.set_title(f"wb22, {rates['trajectories']} trajectories: {rates['ratio']:.2f}x")
        for i, v in enumerate(vals):
            ax.text(i, v, f"{v:.1f} Hz", ha="center", va="bottom")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def wb22_rates(bench_json):
    with open(bench_json) as f:
        b = json.load(f)
    for m in b["models"]:
        if m["model"] == "talos-wb22":
            r = m["results"]
            return dict(trajectories=m["trajectories"], library=m["library"], memmo_hz=r["memmo"]["rate_hz"],
                        baseline_hz=r["croc_nocol"]["rate_hz"], ratio=r["croc_nocol"]["ratio_vs_memmo"],
                        ratio_rounds=r["croc_nocol"]["ratio_rounds"])
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arm6", default=os.path.join(ROOT, "out/library/talos-arm6-avoid.parquet"), help="the library the memory files are made from")
    ap.add_argument("--kd-sizes", default="1000,10000,100000,1000000")
    ap.add_argument("--dims", default="3,5")
    ap.add_argument("--file-sizes", default="1000,10000,100000", help="1e6 arm6 trajectories are ~15 GB: not by default")
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rates", default=None, help="bench/memory_bench.py's JSON: its wb22 rates go into the JSON and the figure")
    ap.add_argument("--tmp", default=os.path.join(ROOT, "target/bench"))
    ap.add_argument("--json", default=os.path.join(ROOT, "target/bench/memory_scaling.json"))
    ap.add_argument("--png", default=os.path.join(ROOT, "target/bench/memory_scaling.png"))
    a = ap.parse_args()
    os.makedirs(a.tmp, exist_ok=True)
    ints = lambda s: [int(float(x)) for x in s.split(",") if x]  # noqa: E731
    t0, load0 = time.time(), os.getloadavg()
    print("== K-D lookup against N (synthetic keys)", flush=True)
    kd = kd_scaling(ints(a.kd_sizes), ints(a.dims), a.queries, a.seed)
    print(f"== memory file against N (from {os.path.relpath(a.arm6, ROOT)})", flush=True)
    files = file_scaling(a.arm6, ints(a.file_sizes), a.tmp, min(a.queries, 200), a.seed)
    rates = wb22_rates(a.rates) if a.rates else None
    if rates:
        print(f"== wb22 ({rates['trajectories']} trajectories): memmo {rates['memmo_hz']:.1f} Hz, cKDTree + Crocoddyl without collision "
              f"{rates['baseline_hz']:.1f} Hz: {rates['ratio']:.2f}x (target >= 3x: {'met' if rates['ratio'] >= 3 else 'NOT met'})")
    res = dict(env=dict(date_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), wall_s=time.time() - t0, loadavg_start=load0,
                        loadavg_end=os.getloadavg(), nproc=os.cpu_count(), args=vars(a)), kd=kd, file=files, wb22=rates)
    with open(a.json, "w") as f:
        json.dump(res, f, indent=1)
    print(f"results: {os.path.relpath(a.json, ROOT)}; figure: {os.path.relpath(plot(res, rates, a.png), ROOT)}")


if __name__ == "__main__":
    main()
