"""A library over a range of pole positions (issue 14 section 1), an experiment, not a test.

From the arm-forward start (where the static warm start gets stuck in front of the pole), the
convergence grid of Fig. 7.3 at several pole positions that no task of the library had
exactly, with the memory of:

* the library over the pole range (task keys (target, pole), queried with the grid's pole),
  under K-D metrics that weigh the pole coordinates by W against the target's (scaling
  1,1,1,W,W);
* the library built for the one default pole (keys = target only), refined at the grid's pole:
  what a memory tied to one pole does when the pole moves.

The static warm start does not depend on the library (its rows are the same in every grid of a
pole). Writes a JSON and a PNG (far-side success and far around against the method, per pole).
Reuses the libraries and grids of earlier runs (each grid resumes), e.g. the main job's.
"""

import argparse
import json
import os
import subprocess
import sys

MEMMO = os.path.join(os.path.dirname(sys.executable), "memmo")
FORWARD = "0,0.0068,-1.07,1.01,-1.76,-0.33"


def sh(*args):
    print("$ memmo " + " ".join(args), flush=True)
    subprocess.run([MEMMO, *args], check=True)


def grid(lib, pole, out, weight=None):
    args = ["grid", "--library", lib, "--pole", pole, "--out", out, "--no-progress"]
    if weight is not None:
        args += ["--pole-weight", str(weight)]
    sh(*args)
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranged", default="out/library/talos-arm6-avoid-forward-pole-range.parquet")
    ap.add_argument("--fixed", default="out/library/talos-arm6-avoid-forward.parquet")
    ap.add_argument("--pole-range", default="0.55:0.65,0.25:0.35")
    ap.add_argument("--poles", default="0.57,0.27;0.61,0.32;0.64,0.34")
    ap.add_argument("--weights", default="0.25,1,4")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--out", default="out/grid/pole-key")
    a = ap.parse_args()
    for lib, extra in ((a.ranged, ["--pole-range", a.pole_range]), (a.fixed, [])):
        sh("build-library", "--model", "talos-arm6", "--n", str(a.n), "--seed", "0", "--start", FORWARD, *extra, "--out", lib, "--no-progress")
    weights = [float(w) for w in a.weights.split(",")]
    results = {}
    for pole in a.poles.split(";"):
        row = {}
        tag = pole.replace(",", "_")
        s = grid(a.fixed, pole, os.path.join(a.out, f"{tag}-fixed"))
        row["static"] = s["static"]
        row["one-pole library"] = s["memory"]
        for w in weights:
            s = grid(a.ranged, pole, os.path.join(a.out, f"{tag}-w{w:g}"), weight=w)
            row[f"pole range, W={w:g}"] = s["memory"]
        results[pole] = row
    keys = ("far_side_success_rate", "far_side_around_rate", "far_side_mean_hand_distance", "success_rate", "mean_iterations", "mean_cost")
    print("\n| pole | warm start | far succ | far around | far dist m | success | mean iter | mean cost |\n|---|---|---:|---:|---:|---:|---:|---:|")
    for pole, row in results.items():
        for name, v in row.items():
            f = [v[k] for k in keys]
            print(f"| ({pole}) | {name} | {100 * f[0]:.1f} % | {100 * f[1]:.1f} % | {f[2]:.3f} | {100 * f[3]:.1f} % | {f[4]:.1f} | {f[5]:.2f} |")
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "pole_key.json"), "w") as f:
        json.dump({"pole_range": a.pole_range, "libraries": {"ranged": a.ranged, "fixed": a.fixed}, "results": results}, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    names = list(next(iter(results.values())))
    width = 0.8 / len(names)
    for ax, k, title in zip(axes, keys[:2], ("far-side success", "far side around the pole")):
        for j, name in enumerate(names):
            ax.bar([i + j * width for i in range(len(results))], [100 * results[p][name][k] for p in results], width, label=name)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(results))], [f"pole ({p})" for p in results])
        ax.set_title(title)
        ax.set_ylabel("% of far-side targets")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"arm6 from the arm-forward start: library over poles {a.pole_range} vs one-pole library")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "pole_key.png"), dpi=120)
    print(f"\nwrote {a.out}/pole_key.json, {a.out}/pole_key.png")


if __name__ == "__main__":
    main()
