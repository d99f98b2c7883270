"""PNG figures of memmo's experiments (matplotlib, Agg backend)."""

from __future__ import annotations

import csv
import json
import os


def _agg():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_grid(out_dir) -> str:
    """Draws ``grid.png`` in ``out_dir`` from its ``grid.csv`` and ``summary.json``: the
    iterations to convergence of the static and the memory warm starts side by side over the
    (y, z) grid (failures hatched), the pole and the initial hand position drawn. Returns the
    path of the PNG."""
    import numpy as np

    out_dir = os.fspath(out_dir)
    with open(os.path.join(out_dir, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(out_dir, "grid.csv")) as f:
        rows = list(csv.DictReader(f))
    g = summary["grid"]
    cap = int(g["max_iter"])
    ys = np.linspace(g["y"][0], g["y"][1], int(g["y"][2]))
    zs = np.linspace(g["z"][0], g["z"][1], int(g["z"][2]))
    ny, nz, nx = len(ys), len(zs), int(g["x"][2])
    plt = _agg()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), constrained_layout=True)
    titles = {"static": "static warm start", "memory": "memory warm start"}
    im = None
    for ax, method in zip(axes, ["memory", "static"]):
        it = np.full((nz, ny), np.nan)
        ok = np.zeros((nz, ny), dtype=bool)
        stuck = []  # far-side targets whose solution stayed in front of the pole
        for r in rows:
            if r["method"] != method:
                continue
            t = int(r["target"])
            iy, iz = (t // nx) % ny, t // (nx * ny)
            if t % nx != 0:
                continue  # several x values: the first x plane is drawn
            it[iz, iy] = float(r["iterations"])
            ok[iz, iy] = r["success"] == "true"
            if r.get("far_side") == "true" and r.get("around") == "false":
                stuck.append((ys[iy], zs[iz]))
        dy = (ys[1] - ys[0]) / 2 if ny > 1 else 0.01
        dz = (zs[1] - zs[0]) / 2 if nz > 1 else 0.01
        extent = [ys[0] - dy, ys[-1] + dy, zs[0] - dz, zs[-1] + dz]
        im = ax.imshow(it, origin="lower", extent=extent, vmin=0, vmax=cap, cmap="viridis_r", aspect="auto")
        fail = np.ma.masked_where(ok, np.ones_like(it))
        ax.contourf(ys, zs, fail, levels=[0.5, 1.5], hatches=["xx"], colors="none") if ny > 1 and nz > 1 else None
        pole_y = g["pole"][1]
        ax.axvspan(pole_y - 0.01, pole_y + 0.01, color="gold", alpha=0.9, label="pole")
        hy, hz = g["hand0"][1], g["hand0"][2]
        ax.plot([hy], [hz], marker="*", color="red", markersize=14, clip_on=False, label="initial hand")
        if stuck:
            sy, sz = zip(*stuck)
            ax.plot(sy, sz, "o", mfc="none", mec="white", markersize=5, label="stuck in front of the pole")
        s = summary[method]
        rate = lambda v: "-" if v is None else f"{100 * v:.0f}%"
        around = f", around {rate(s.get('far_side_around_rate'))}" if "far_side_around_rate" in s else ""
        ax.set_title(f"{titles[method]}\nsuccess {rate(s['success_rate'])} (far side {rate(s['far_side_success_rate'])}{around}), mean iter {s['mean_iterations']:.1f}", fontsize=9)
        ax.set_xlabel("target y (m)")
        ax.set_ylabel("target z (m)")
        ax.legend(loc="upper right", fontsize=7)
    fig.colorbar(im, ax=axes, label=f"iterations to convergence (cap {cap}; hatched: not reached)")
    fig.suptitle(f"avoid OCP, targets at x = {g['x'][0]:.2f} m: memory of motion vs static warm start", fontsize=10)
    path = os.path.join(out_dir, "grid.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
