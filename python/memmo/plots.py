"""PNG figures of memmo's experiments (matplotlib, Agg backend)."""

from __future__ import annotations

import csv
import json
import os
import warnings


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
        def rate(v):
            return "-" if v is None else f"{100 * v:.0f}%"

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


def _read_run(out_dir):
    import numpy as np
    import pyarrow.parquet as pq

    out_dir = os.fspath(out_dir)
    with open(os.path.join(out_dir, "summary.json")) as f:
        summary = json.load(f)

    def table(name):
        path = os.path.join(out_dir, name)
        if not os.path.exists(path):
            return None
        t = pq.read_table(path)
        cols = {}
        for n in t.column_names:
            c = t.column(n)
            if str(c.type).startswith("fixed_size_list"):
                width = c.type.list_size
                vals = c.combine_chunks()
                # the child values include the slots of null rows (flatten() would drop them)
                child = vals.values.slice(vals.offset * width, len(vals) * width)
                flat = np.array(child.to_numpy(zero_copy_only=False), dtype=float).reshape(-1, width)
                valid = np.asarray(vals.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
                flat[~valid] = np.nan
                cols[n] = flat
            elif str(c.type) in ("double", "uint64", "bool"):
                cols[n] = np.array([np.nan if v is None else v for v in c.to_pylist()], dtype=float)
            else:
                cols[n] = c.to_pylist()
        return cols, pq.read_metadata(path).metadata or {}

    log = table("log.parquet")
    joints = None
    if log is not None and b"joint_names" in log[1]:
        joints = json.loads(log[1][b"joint_names"].decode())
    return summary, (log[0] if log else None), (table("cycles.parquet") or (None,))[0], (table("memory.parquet") or (None,))[0], joints


def plot_mpc(out_dir) -> list:
    """Draws the figures of a closed-loop run (``memmo mpc``) from the files in ``out_dir``:
    ``joints.png`` (measured joint positions and applied torques, as thesis Figs. 4.3 and 7.4),
    ``tracking.png`` (hand against target per axis, with the pole and the forearm clearance for
    the avoid scenario, as Figs. 4.4 and 7.5), ``cost.png`` (the MPC cost per cycle with the
    memory's proposals, their cost and the acceptances marked, as Fig. 7.6, and the cycle time,
    as Fig. 4.10). Returns the paths written."""
    import numpy as np

    out_dir = os.fspath(out_dir)
    summary, log, cycles, memory, joints = _read_run(out_dir)
    plt = _agg()
    paths = []
    title = (f"{summary['scenario']} on {summary['model']}, feedback {summary['feedback']}, latency {summary['latency']}"
             + (", with memory" if summary.get("memory") else ""))
    t = log["t"]
    ff = log["q"].shape[1] != log["v"].shape[1]
    q = log["q"][:, 7:] if ff else log["q"]
    tau = log["tau"]
    names = joints[1:] if ff and joints and len(joints) == q.shape[1] + 1 else (joints or [])
    if len(names) != q.shape[1]:
        names = [f"joint {i}" for i in range(q.shape[1])]
    # joints.png: positions and torques (the left arm and torso for manipulation, every joint
    # otherwise; at most 12 curves per panel)
    sel = [i for i, n in enumerate(names) if n.startswith(("arm_left", "torso"))] or list(range(q.shape[1]))
    sel = sel[:12]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, constrained_layout=True)
    for i in sel:
        axes[0].plot(t, q[:, i], lw=1, label=names[i])
        axes[1].plot(t, tau[:, i], lw=0.8, label=names[i])
    axes[0].set_ylabel("measured position (rad)")
    axes[1].set_ylabel("applied torque (N m)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=7, ncol=4, loc="upper right")
    fig.suptitle(f"{title}\ntorque oscillation {summary['torque_oscillation']:.3g} N m, clipped {100 * summary['torque_clipped_fraction']:.1f} % of the steps"
                 + (", fell" if summary.get("fell") else ""), fontsize=9)
    p = os.path.join(out_dir, "joints.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # tracking.png: hand vs target
    target, hand = log["target"], log["hand"]
    has_target = np.isfinite(target).any()
    avoid = summary["scenario"] == "avoid"
    rows = 4 if avoid else 3
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.1 * rows + 0.8), sharex=True, constrained_layout=True)
    for k, ax in enumerate(axes[:3]):
        ax.plot(t, hand[:, k], lw=1.2, label="hand (plant)")
        if has_target:
            ax.plot(t, target[:, k], "--", lw=1.0, label="target")
        ax.set_ylabel(f"{'xyz'[k]} (m)")
    if avoid:
        pole = summary.get("pole")
        if pole:
            axes[1].axhline(pole[1], color="gold", lw=2, label="pole y")
            axes[0].axhline(pole[0], color="gold", lw=2, label="pole x")
        axes[3].plot(t, log["clearance"], lw=1, label="forearm - pole clearance (plant)")
        axes[3].axhline(0.0, color="k", lw=0.5)
        axes[3].set_ylabel("clearance (m)")
        axes[3].legend(fontsize=7)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[1].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    err = summary.get("hand_rms_error_m")
    extra = f", stuck {100 * summary['stuck_fraction']:.0f} % of the time" if summary.get("stuck_fraction") is not None else ""
    fig.suptitle(f"{title}\nhand-target RMS {err:.3f} m{extra}" if err is not None else title, fontsize=9)
    p = os.path.join(out_dir, "tracking.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    # cost.png: MPC cost, memory proposals and acceptances; cycle time
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    ct, cost, ms = cycles["t"], cycles["cost"], cycles["cycle_ms"]
    axes[0].semilogy(ct, cost, lw=1, label="MPC cost (new iterate)")
    if memory is not None and len(memory["t_arrive"]):
        ta, mc, cc, acc = memory["t_arrive"], memory["memory_cost"], memory["current_cost"], memory["accepted"] > 0.5
        axes[0].semilogy(ta, cc, ".", ms=4, color="tab:blue", alpha=0.6, label="shifted MPC solution at a proposal")
        axes[0].semilogy(ta[~acc], mc[~acc], "x", ms=4, color="tab:gray", label="memory proposal, rejected")
        axes[0].semilogy(ta[acc], mc[acc], "o", ms=6, mfc="none", color="tab:red", label="memory proposal, accepted")
        for x in ta[acc]:
            axes[0].axvline(x, color="tab:red", lw=0.5, alpha=0.5)
    axes[0].set_ylabel("cost")
    axes[0].legend(fontsize=7)
    axes[1].plot(ct, ms, ".", ms=2)
    axes[1].set_ylabel("MPC cycle (ms)")
    axes[1].set_xlabel("time (s)")
    mem = ""
    if summary.get("memory_queries") is not None:
        mem = f", memory: {summary['memory_queries']} queries, {summary['memory_accepted']} accepted"
    fig.suptitle(f"{title}\nMPC {summary['mpc_rate_hz']:.0f} Hz (cycle p50 {summary['solve_ms_p50']:.2f} ms, p99 {summary['solve_ms_p99']:.2f} ms){mem}", fontsize=9)
    p = os.path.join(out_dir, "cost.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def plot_walk(out_dir) -> list:
    """Draws the figures of a walking run (``memmo walk``) from the files in ``out_dir``:
    ``feet.png`` (measured against desired sole positions in x and z, as thesis Fig. 5.4),
    ``cop.png`` (the measured centre of pressure and CoM against the soles in contact, in x and y,
    as Figs. 5.6-5.7), ``timing.png`` (the MPC cycle time, as Fig. 5.8) and ``forces.png`` (the
    normal forces the MPC predicts at knot 0 against the plant's, per foot, as Fig. 5.13).
    Returns the paths written."""
    import numpy as np

    out_dir = os.fspath(out_dir)
    summary, log, cycles, _memory, _joints = _read_run(out_dir)
    plt = _agg()
    paths = []
    title = f"walk on {summary['model']} ({summary.get('options', {}).get('gait', '?')}), feedback {summary['feedback']}, latency {summary['latency']}"
    t = log["t"]
    feet, ref, force, cop, com = log["feet"], log["feet_reference"], log["feet_force"], log["feet_cop"], log["com"]
    colors = ("tab:blue", "tab:red")
    # feet.png (Fig. 5.4)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    for i, (name, c) in enumerate(zip(("left", "right"), colors)):
        for ax, k, lab in ((axes[0], 0, "x"), (axes[1], 2, "z")):
            ax.plot(t, feet[:, 3 * i + k], color=c, lw=1.2, label=f"{name} measured")
            ax.plot(t, ref[:, 3 * i + k], color=c, lw=1, ls="--", label=f"{name} desired")
            ax.set_ylabel(f"sole {lab} (m)")
    axes[0].legend(fontsize=8, ncol=2)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(title)
    paths.append(os.path.join(out_dir, "feet.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # cop.png (Figs. 5.6-5.7): the CoP of both soles, the CoM, and the extent of the soles in
    # contact along each axis
    fz = force[:, [2, 5]]
    on = fz > 0.02 * np.nanmax(fz.sum(axis=1))
    w = np.where(on, fz, 0.0)
    tot = w.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = np.nansum(np.stack([w[:, 0] * cop[:, 0], w[:, 1] * cop[:, 3]]), axis=0) / tot
        cy = np.nansum(np.stack([w[:, 0] * cop[:, 1], w[:, 1] * cop[:, 4]]), axis=0) / tot
    cx[tot <= 0] = np.nan
    cy[tot <= 0] = np.nan
    half = (0.10, 0.05)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    for ax, k, cp, lab in ((axes[0], 0, cx, "x"), (axes[1], 1, cy, "y")):
        lo = np.where(on, feet[:, [k, 3 + k]] - half[k], np.nan)
        hi = np.where(on, feet[:, [k, 3 + k]] + half[k], np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # steps with no sole in contact
            lo_env, hi_env = np.nanmin(lo, axis=1), np.nanmax(hi, axis=1)
        ax.fill_between(t, lo_env, hi_env, color="0.85", label="soles in contact")
        for i, c in enumerate(colors):
            ax.plot(t, np.where(on[:, i], feet[:, 3 * i + k], np.nan), color=c, lw=0.8, label=("left" if i == 0 else "right") + " sole centre")
        ax.plot(t, cp, color="k", lw=1, label="CoP (measured)")
        ax.plot(t, com[:, k], color="tab:green", lw=1, label="CoM")
        ax.set_ylabel(f"{lab} (m)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(f"{title}\nCoP inside the support {100 * summary.get('cop_inside_fraction', float('nan')):.1f} % of the stance time")
    paths.append(os.path.join(out_dir, "cop.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # timing.png (Fig. 5.8)
    fig, ax = plt.subplots(figsize=(10, 3.5), constrained_layout=True)
    ok = ~np.isnan(cycles["cycle_ms"])
    ax.plot(cycles["t"][ok], cycles["cycle_ms"][ok], lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("MPC cycle (ms)")
    ax.set_title(f"{title}\n{summary['mpc_rate_hz']:.1f} Hz, p50 {summary['solve_ms_p50']:.1f} ms, p99 {summary['solve_ms_p99']:.1f} ms")
    paths.append(os.path.join(out_dir, "timing.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # forces.png (Fig. 5.13): predicted (cycle) vs measured (plant step) normal forces
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    pred = cycles.get("predicted_fz")
    for i, (ax, name) in enumerate(zip(axes, ("left", "right"))):
        ax.plot(t, fz[:, i], lw=0.8, color="0.4", label="measured (plant)")
        if pred is not None:
            ax.step(cycles["t"], pred[:, i], where="post", lw=1, color=colors[i], label="predicted by the MPC (knot 0)")
        ax.set_ylabel(f"{name} f_z (N)")
        ax.legend(fontsize=8)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(title)
    paths.append(os.path.join(out_dir, "forces.png"))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
