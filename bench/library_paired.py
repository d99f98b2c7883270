"""memmo's planner on the baseline's own targets: success, target by target.

`scripts/bench-library` compares success rates over different targets (memmo draws until N
succeed, the baseline plans its N). This plans every `theta` of a baseline library
(`../shared/anchors/py_library_baseline.py --out FILE`) with one `memmo.ReachPlanner` and
prints how the two statuses pair up.

    python bench/library_paired.py --baseline target/anchors/library/baseline_talos-arm6_n1000.parquet \
        --model talos-arm6 [--collision meshes] [--seed 0]
"""

import argparse
import collections
import sys
import time

import numpy as np
import pyarrow.parquet as pq

import memmo


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="a baseline library (Parquet, columns theta and status)")
    ap.add_argument("--model", required=True, choices=["talos-arm6", "talos-wb22"])
    ap.add_argument("--collision", default="meshes", choices=["meshes", "hulls", "capsules"])
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    t = pq.read_table(a.baseline, columns=["theta", "status"]).to_pydict()
    base = [s.split("@")[0] for s in t["status"]]
    planner = memmo.ReachPlanner(a.model, seed=a.seed, collision=a.collision)
    ours = []
    t0 = time.perf_counter()
    for i, theta in enumerate(t["theta"]):
        ours.append(planner.plan(np.asarray(theta), task_id=i)["status"].split("@")[0])
        if (i + 1) % 100 == 0:
            print(f"{i + 1}/{len(base)} planned", file=sys.stderr)
    wall = time.perf_counter() - t0
    pairs = collections.Counter(zip(base, ours))
    print(f"{a.model}, {len(base)} baseline targets, memmo --collision {a.collision} ({wall:.1f} s in one process)")
    print(f"baseline ok {base.count('ok')}, memmo ok {ours.count('ok')}")
    print(f"{'baseline':<28} {'memmo':<28} targets")
    for (b, m), n in sorted(pairs.items(), key=lambda kv: -kv[1]):
        print(f"{b:<28} {m:<28} {n}")


if __name__ == "__main__":
    main()
