"""Side-by-side tables of closed-loop runs (the ``summary.json`` of ``memmo mpc`` folders).

    python -m memmo.compare [--keys k1,k2,...] [--markdown] NAME=DIR [NAME=DIR ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

DEFAULT_KEYS = [
    "fell",
    "hand_rms_error_m",
    "torque_oscillation",
    "torque_clipped_fraction",
    "mpc_rate_hz",
    "solve_ms_p50",
    "solve_ms_p99",
    "real_time_factor",
    "stuck_fraction",
    "min_clearance_m",
    "arm_pole_contacts",
    "memory_queries",
    "memory_accepted",
]


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.3e}"
        return f"{v:.4g}" if abs(v) < 10 else f"{v:.1f}"
    return str(v)


def table(runs: dict, keys=None, markdown=False) -> str:
    """A table with one column per run (``{name: summary dict}``) and one row per key."""
    keys = keys or DEFAULT_KEYS
    names = list(runs)
    rows = [[k] + [_fmt(runs[n].get(k)) for n in names] for k in keys if any(k in runs[n] for n in names)]
    head = ["key"] + names
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * len(names)) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(out)
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    def line(r):
        return "  ".join(c.ljust(widths[0]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r))

    return "\n".join([line(head)] + [line(r) for r in rows])


def load(dirs) -> dict:
    runs = {}
    for d in dirs:
        name, _, path = d.partition("=") if "=" in d else (os.path.basename(os.path.normpath(d)), "", d)
        with open(os.path.join(path, "summary.json")) as f:
            runs[name] = json.load(f)
    return runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m memmo.compare", description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="NAME=DIR or DIR (a memmo mpc output folder)")
    ap.add_argument("--keys", help="comma-separated summary keys (default: the closed-loop figures)")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args(argv)
    try:
        runs = load(a.runs)
    except (OSError, ValueError) as e:
        print(f"memmo: error: {e}", file=sys.stderr)
        return 1
    print(table(runs, a.keys.split(",") if a.keys else None, a.markdown))
    return 0


if __name__ == "__main__":
    sys.exit(main())
