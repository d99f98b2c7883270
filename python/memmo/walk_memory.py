"""What the walking memory buys the first solve of the walking MPC (issue 12 section 4).

    python -m memmo.walk_memory LIBRARY [--step-lengths 0.08,0.12,...] [--model talos-legs14]

For each step length, the first solve of `memmo walk` (gait 1, to convergence) from the static
warm start and from the library's nearest trajectory (taken by Alg. 3's cost rule); prints the
iterations, the wall time and the decision side by side (a Markdown table with ``--markdown``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile


def first_solves(library, step_lengths, model="talos-legs14"):
    """Rows ``{step_length, static_iterations, static_s, memory_iterations, memory_s, accepted,
    distance, static_cost, memory_cost, final_cost_static, final_cost_memory}``."""
    from . import run_walk

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k, length in enumerate(step_lengths):
            common = dict(gait="1", steps=6, step_length=float(length), model=model, duration=0.02, latency="fixed:20", plot=False)
            s = run_walk(os.path.join(tmp, f"s{k}"), **common)
            m = run_walk(os.path.join(tmp, f"m{k}"), memory=os.fspath(library), **common)
            im = m["initial_memory"]
            rows.append(dict(step_length=float(length), static_iterations=s["initial_iterations"], static_s=s["initial_solve_s"],
                             memory_iterations=m["initial_iterations"], memory_s=m["initial_solve_s"], accepted=im["accepted"],
                             distance=im["distance"], static_cost=im["static_cost"], memory_cost=im["memory_cost"],
                             final_cost_static=s["initial_cost"], final_cost_memory=m["initial_cost"]))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m memmo.walk_memory", description=__doc__.splitlines()[0])
    ap.add_argument("library")
    ap.add_argument("--step-lengths", default="0.06,0.1,0.14,0.18,0.22,0.26")
    ap.add_argument("--model", default="talos-legs14")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args(argv)
    try:
        lengths = [float(v) for v in a.step_lengths.split(",")]
        rows = first_solves(a.library, lengths, a.model)
    except (ValueError, RuntimeError, OSError) as e:
        print(f"memmo: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1
    head = ["step length m", "static iters", "static s", "memory iters", "memory s", "accepted", "key distance", "warm-start cost static / memory",
            "solved cost static / memory"]
    lines = []
    for r in rows:
        lines.append([f"{r['step_length']:.3f}", str(r["static_iterations"]), f"{r['static_s']:.2f}", str(r["memory_iterations"]), f"{r['memory_s']:.2f}",
                      "yes" if r["accepted"] else "no", f"{r['distance']:.3f}", f"{r['static_cost']:.1f} / {r['memory_cost']:.1f}",
                      f"{r['final_cost_static']:.2f} / {r['final_cost_memory']:.2f}"])
    fewer = sum(r["memory_iterations"] < r["static_iterations"] for r in rows)
    if a.markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for row in lines:
            print("| " + " | ".join(row) + " |")
    else:
        w = [max(len(h), *(len(row[i]) for row in lines)) for i, h in enumerate(head)]
        print("  ".join(h.rjust(w[i]) for i, h in enumerate(head)))
        for row in lines:
            print("  ".join(v.rjust(w[i]) for i, v in enumerate(row)))
    print(f"memory warm start: fewer first-solve iterations on {fewer} of {len(rows)} walks; "
          f"mean {sum(r['static_iterations'] for r in rows) / len(rows):.1f} static, {sum(r['memory_iterations'] for r in rows) / len(rows):.1f} memory")
    return 0


if __name__ == "__main__":
    sys.exit(main())
