"""What `memmo view` draws: Talos' example-robot-data meshes as meshcat commands, link poses from
memmo's forward kinematics, and the data of a library file, a grid folder or a closed-loop run.

Everything the page needs is a JSON-able dict (``kind``, ``scene``, ``links``, ...); link poses are
float32 3x4 matrices (row-major, the rotation then the translation), base64 encoded, one block of
``len(links) * 12`` floats per sample.
"""

from __future__ import annotations

import base64
import json
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Optional

import numpy as np

from .. import _core


class ViewError(Exception):
    """A bad input of `memmo view`: printed as one ``memmo: ...`` line, exit code 2."""


# URDF material names of talos_reduced.urdf that carry no colour of their own.
_COLOURS = {"LightGrey": 0xB8B8B8, "DarkGrey": 0x505050, "Grey": 0x808080, "Black": 0x202020, "White": 0xF0F0F0}


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def urdf_path() -> Path:
    """The URDF the presets are built from (example-robot-data's talos_reduced.urdf)."""
    return Path(_core.robot_data_dir()) / "talos_data" / "robots" / "talos_reduced.urdf"


def _resolve_mesh(filename: str, robots: Path) -> Path:
    prefix = "package://example-robot-data/robots/"
    if filename.startswith(prefix):
        return robots / filename[len(prefix):]
    if filename.startswith("package://"):
        return robots / filename[len("package://"):].split("/", 1)[1]
    return Path(filename)


def robot_visuals(model) -> list[dict]:
    """The URDF's visual meshes of the links that `model` has frames for: link, mesh file, scale,
    origin (4x4 in the link frame), colour."""
    path = urdf_path()
    if not path.is_file():
        raise ViewError(f"the robot's URDF is missing: {path} (example-robot-data not installed?)")
    robots = Path(_core.robot_data_dir())
    root = ET.parse(path).getroot()
    colours = dict(_COLOURS)
    for mat in root.findall("material"):
        c = mat.find("color")
        if c is not None and mat.get("name"):
            rgba = [float(v) for v in c.get("rgba", "0.7 0.7 0.7 1").split()]
            colours[mat.get("name")] = (int(rgba[0] * 255) << 16) | (int(rgba[1] * 255) << 8) | int(rgba[2] * 255)
    names = set(model.frame_names)
    out = []
    for link in root.findall("link"):
        name = link.get("name")
        if name not in names:
            continue
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            file = _resolve_mesh(mesh.get("filename"), robots)
            if not file.is_file():
                raise ViewError(f"a mesh of the robot is missing: {file}")
            origin = np.eye(4)
            o = vis.find("origin")
            if o is not None:
                origin[:3, :3] = _rpy_matrix([float(v) for v in o.get("rpy", "0 0 0").split()])
                origin[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
            scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
            mat = vis.find("material")
            colour = colours.get(mat.get("name") if mat is not None else "", 0xB8B8B8)
            out.append({"link": name, "file": file, "scale": scale, "origin": origin, "colour": colour})
    if not out:
        raise ViewError(f"no visual mesh of {model.name} found in {path}")
    return out


def scene_commands(visuals: list[dict]) -> tuple[list[str], list[str]]:
    """meshcat ``set_object`` / ``set_transform`` commands (msgpack, base64) that load the robot's
    meshes under ``/robot/<link>/<k>``; returns (commands, links in pose order)."""
    import umsgpack
    from meshcat import geometry as g
    from meshcat.commands import SetObject, SetTransform
    from meshcat.path import Path as MPath

    commands, links, count = [], [], {}
    for v in visuals:
        if v["link"] not in links:
            links.append(v["link"])
        k = count.get(v["link"], 0)
        count[v["link"]] = k + 1
        path = MPath(("robot", v["link"], f"v{k}"))
        origin = v["origin"].copy()
        origin[:3, :3] = origin[:3, :3] @ np.diag(v["scale"])
        geom = g.StlMeshGeometry.from_file(str(v["file"]))
        mat = g.MeshLambertMaterial(color=v["colour"])
        for cmd in (SetObject(geom, mat, path.append("mesh")), SetTransform(origin, path)):
            commands.append(base64.b64encode(umsgpack.packb(cmd.lower())).decode())
    return commands, links


class Poser:
    """Link placements of a preset from memmo's forward kinematics."""

    def __init__(self, model, links: list[str]):
        self.model = model
        self.data = model.create_data()
        self.links = links
        self.ids = [model.frame_id(n) for n in links]

    def frame(self, q) -> np.ndarray:
        _core.frames_forward_kinematics(self.model, self.data, np.asarray(q, dtype=float))
        out = np.empty((len(self.ids), 12), dtype=np.float32)
        for i, f in enumerate(self.ids):
            M = _core.frame_placement(self.model, self.data, f)
            out[i, :9] = M[:3, :3].ravel()
            out[i, 9:] = M[:3, 3]
        return out

    def placement(self, q, frame: str) -> np.ndarray:
        _core.frames_forward_kinematics(self.model, self.data, np.asarray(q, dtype=float))
        return np.asarray(_core.frame_placement(self.model, self.data, self.model.frame_id(frame)))

    def frames_b64(self, qs) -> str:
        return base64.b64encode(np.stack([self.frame(q) for q in qs]).tobytes()).decode()


def _robot(preset: str) -> tuple[Any, Poser, list[str]]:
    model = _core.load_model(preset)
    cmds, links = scene_commands(robot_visuals(model))
    return model, Poser(model, links), cmds


def _finite(v):
    if v is None:
        return None
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _floor_z(poser: Poser, q) -> float:
    return float(min(poser.placement(q, f)[2, 3] for f in ("left_sole_link", "right_sole_link")))


# ---------------------------------------------------------------------------------------------
# what PATH is


def detect(path: Path) -> str:
    """``library``, ``grid`` or ``run``; a ViewError for anything else."""
    if not path.exists():
        raise ViewError(f"no such file or folder: {path}")
    if path.is_file():
        if path.suffix != ".parquet":
            raise ViewError(f"{path} is neither a library (.parquet) nor a grid or run folder")
        return "library"
    if (path / "log.parquet").is_file():
        return "run"
    if (path / "grid.parquet").is_file() or (path / "grid.csv").is_file():
        return "grid"
    raise ViewError(f"{path} is none of a library file, a grid folder (grid.parquet) or a run folder (log.parquet)")


# ---------------------------------------------------------------------------------------------
# a library


class LibraryView:
    kind = "library"

    def __init__(self, path: Path):
        try:
            self.lib = _core.Library.open(str(path))
        except Exception as e:  # the library's own typed error, in one line
            raise ViewError(f"{path}: not a readable library ({str(e).splitlines()[0]})") from None
        self.path = path
        meta = self.lib.meta
        self.meta = meta
        self.model, self.poser, self.cmds = _robot(meta["model"])
        nq = self.model.nq
        rec0 = self.lib.record(0)
        self.x0 = np.asarray(rec0["x0"], dtype=float)
        base = self.poser.placement(self.x0[:nq], "base_link") if self.model.nq != self.model.nv else np.eye(4)
        self.base = base
        self.records = {}
        ok, failed = [], []
        for i in self.lib.ids:
            r = self.lib.record(i)
            th = (base[:3, :3] @ np.asarray(r["theta"], dtype=float) + base[:3, 3]).tolist()
            item = {"id": int(r["id"]), "target": th, "status": r["status"], "cost": _finite(r["cost"])}
            (ok if r["status"] == "ok" and r["xs"] is not None else failed).append(item)
        self.ok, self.failed = ok, failed
        if not ok:
            raise ViewError(f"{path}: the library holds no successful trajectory to show")

    def obstacle(self) -> Optional[dict]:
        ob = self.meta.get("obstacle")
        if not ob:
            return None
        c = self.base[:3, :3] @ np.array([ob["x"], ob["y"], ob.get("z", 0.0)]) + self.base[:3, 3]
        return {"center": c.tolist(), "radius": ob["radius"], "length": ob["length"]}

    def trajectory(self, tid: int) -> dict:
        r = self.lib.record(int(tid))
        if r["xs"] is None:
            raise ViewError(f"trajectory {tid} failed ({r['status']}): nothing to play")
        qs = np.asarray(r["xs"])[:, : self.model.nq]
        dt = float(self.meta["dt"])
        return {"id": int(tid), "dt": dt, "n": len(qs), "frames": self.poser.frames_b64(qs),
                "cost": _finite(r["cost"]), "status": r["status"]}

    def page_data(self, embed: Optional[list[int]] = None) -> dict:
        d = {"kind": "library", "title": f"library {self.path.name}", "scene": self.cmds, "links": self.poser.links,
             "floor": _floor_z(self.poser, self.x0[: self.model.nq]), "obstacle": self.obstacle(),
             "ok": self.ok, "failed": self.failed,
             "info": {"model": self.meta["model"], "trajectories": len(self.ok), "failed": len(self.failed),
                      "horizon": self.meta["T"], "dt": self.meta["dt"], "ocp": self.meta.get("ocp")},
             "initial": self.trajectory(self.ok[0]["id"]), "embedded": {}}
        for i in embed or []:
            d["embedded"][str(i)] = self.trajectory(i)
        return d


# ---------------------------------------------------------------------------------------------
# a grid folder


class GridView:
    kind = "grid"

    def __init__(self, path: Path):
        import pyarrow.parquet as pq

        self.path = path
        try:
            summary = json.loads((path / "summary.json").read_text())
            table = pq.read_table(path / "grid.parquet").to_pylist()
        except (OSError, ValueError) as e:
            raise ViewError(f"{path}: not a readable grid folder ({str(e).splitlines()[0]})") from None
        self.summary = summary
        g = summary.get("grid", {})
        lib = g.get("library")
        self.library_path = None
        if lib:  # as written by memmo grid: relative to where it ran, often the repository root
            cands = [Path(lib)] + [a / lib for a in path.resolve().parents]
            self.library_path = next((c for c in cands if c.is_file()), Path(lib))
        self.max_iter = int(g.get("max_iter", 100))
        self.k = int(g.get("k", 1))
        targets: dict[int, dict] = {}
        for row in table:
            t = targets.setdefault(int(row["target"]), {"target": int(row["target"]), "xyz": [row["x"], row["y"], row["z"]]})
            t[row["method"]] = {"iterations": row["iterations"], "success": row["success"], "reached": row["reached"],
                                "around": row["around"], "cost": _finite(row["cost"]), "far_side": row["far_side"]}
        self.targets = [targets[i] for i in sorted(targets)]
        if not self.targets:
            raise ViewError(f"{path}: the grid holds no target")
        if self.library_path is None or not self.library_path.is_file():
            raise ViewError(f"{path}: the grid's library {lib} is missing (needed to re-solve a cell)")
        self.lib = LibraryView(self.library_path)
        self.memory = None

    def solve(self, target: int, method: str) -> dict:
        """Re-solves one cell as `memmo grid` did: the grid folder stores no solutions."""
        if method not in ("static", "memory"):
            raise ViewError(f"unknown warm start {method!r} (static or memory)")
        cell = next((t for t in self.targets if t["target"] == int(target)), None)
        if cell is None:
            raise ViewError(f"the grid has no target {target}")
        if self.memory is None:
            pole = self.summary.get("grid", {}).get("pole")
            self.memory = _core.Memory.open(str(self.library_path), pole=tuple(pole) if pole else None)
        xyz = np.asarray(cell["xyz"], dtype=float)
        if method == "static":
            r = self.memory.solve_static(xyz, maxiter=self.max_iter)
            iters = int(r.iterations)
        else:
            first = self.memory.query(xyz, k=self.k, refine_iters=2)
            r = self.memory.refine(xyz, first.xs, first.us, iters=max(self.max_iter - 2, 0))
            iters = 2 + int(r.iterations)
        qs = np.asarray(r.xs)[:, : self.lib.model.nq]
        return {"id": f"{method} {target}", "dt": float(self.lib.meta["dt"]), "n": len(qs),
                "frames": self.lib.poser.frames_b64(qs), "cost": float(r.cost), "iterations": iters,
                "grid_iterations": cell[method]["iterations"], "method": method, "target": int(target)}

    def page_data(self, embed=None) -> dict:
        L = self.lib
        return {"kind": "grid", "title": f"grid {self.path.name}", "scene": L.cmds, "links": L.poser.links,
                "floor": _floor_z(L.poser, L.x0[: L.model.nq]), "obstacle": L.obstacle(), "targets": self.targets,
                "info": {"library": str(self.library_path), "targets": len(self.targets), "max_iter": self.max_iter},
                "initial": L.trajectory(L.ok[0]["id"]) | {"iterations": None}, "embedded": {}}


# ---------------------------------------------------------------------------------------------
# a closed-loop run folder


_PRESET_BY_NQ = {6: "talos-arm6", 21: "talos-legs14", 29: "talos-wb22", 39: "talos-full"}


class RunView:
    kind = "run"

    def __init__(self, path: Path, fps: float = 50.0):
        import pyarrow.parquet as pq

        self.path = path
        try:
            summary = json.loads((path / "summary.json").read_text()) if (path / "summary.json").is_file() else {}
            table = pq.read_table(path / "log.parquet")
        except (OSError, ValueError) as e:
            raise ViewError(f"{path}: not a readable run folder ({str(e).splitlines()[0]})") from None
        if "q" not in table.column_names or "t" not in table.column_names or table.num_rows == 0:
            raise ViewError(f"{path}/log.parquet has no q / t rows: not a memmo mpc or walk log")
        self.summary = summary
        t = np.asarray(table.column("t").to_numpy(), dtype=float)
        q = np.asarray(table.column("q").combine_chunks().flatten().to_numpy(), dtype=float).reshape(len(t), -1)
        preset = summary.get("model") or _PRESET_BY_NQ.get(q.shape[1])
        if preset is None:
            raise ViewError(f"{path}: cannot tell the model of a log with nq = {q.shape[1]}")
        self.model, self.poser, self.cmds = _robot(preset)
        if self.model.nq != q.shape[1]:
            raise ViewError(f"{path}: the log's q has {q.shape[1]} entries, {preset} has nq = {self.model.nq}")
        dt_log = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        step = max(1, int(round(1.0 / (fps * dt_log))))
        idx = np.arange(0, len(t), step)
        self.t, self.idx = t[idx], idx
        self.frames = self.poser.frames_b64(q[idx])

        def col(name, dim):
            if name not in table.column_names:
                return None
            c = table.column(name).combine_chunks()
            vals = c.to_pylist()
            return [(None if vals[i] is None else [(_finite(float(x)) if x is not None else None) for x in vals[i]])
                    for i in idx]

        self.target = col("target", 3)
        self.hand = col("hand", 3)
        feet, force, cop, yaw = col("feet", 6), col("feet_force", 6), col("feet_cop", 6), col("feet_yaw", 2)
        self.forces_logged = force is not None
        if feet is None:  # no walking columns: the soles from the kinematics, in contact when on the floor
            feet, yaw = [], []
            for qi in q[idx]:
                L, R = self.poser.placement(qi, "left_sole_link"), self.poser.placement(qi, "right_sole_link")
                feet.append(L[:3, 3].tolist() + R[:3, 3].tolist())
                yaw.append([math.atan2(L[1, 0], L[0, 0]), math.atan2(R[1, 0], R[0, 0])])
        self.feet, self.force, self.cop, self.yaw = feet, force, cop, yaw
        self.floor = 0.0 if self.model.nq != self.model.nv else _floor_z(self.poser, q[0])

    def supports(self) -> list:
        """Per sample: the support polygon (convex hull of the 20 x 10 cm sole boxes in contact)."""
        out = []
        for i in range(len(self.t)):
            pts = []
            for s in range(2):
                p = self.feet[i][3 * s: 3 * s + 3]
                if None in p:
                    continue
                if self.force is not None:
                    fz = self.force[i][3 * s + 2]
                    if fz is None or fz < 1.0:
                        continue
                elif p[2] > self.floor + 0.01:
                    continue
                c, sn = math.cos(self.yaw[i][s] or 0.0), math.sin(self.yaw[i][s] or 0.0)
                for dx, dy in ((0.1, 0.05), (-0.1, 0.05), (-0.1, -0.05), (0.1, -0.05)):
                    pts.append((p[0] + c * dx - sn * dy, p[1] + sn * dx + c * dy))
            out.append(_hull(pts))
        return out

    def page_data(self, embed=None) -> dict:
        pole = self.summary.get("pole")
        obstacle = None
        if pole:
            obstacle = {"center": [pole[0], pole[1], self.floor + 1.0], "radius": pole[2] if len(pole) > 2 else 0.02,
                        "length": 2.0}
        keys = ["scenario", "model", "feedback", "latency", "duration_s", "fell", "hand_rms_error_m", "hand_final_error_m",
                "min_clearance_m", "arm_pole_contacts", "mpc_rate_hz", "solve_ms_p50", "solve_ms_p99", "real_time_factor",
                "memory", "memory_accepted", "memory_answers", "torque_oscillation", "com_travel_m",
                "cop_inside_fraction", "steps_completed", "base_drop_m", "foot_slip_m"]
        summary = {k: self.summary[k] for k in keys if k in self.summary}
        return {"kind": "run", "title": f"run {self.path.name}", "scene": self.cmds, "links": self.poser.links,
                "floor": self.floor, "obstacle": obstacle, "summary": summary, "forces_logged": self.forces_logged,
                "run": {"t": self.t.tolist(), "frames": self.frames, "n": len(self.t), "target": self.target,
                        "hand": self.hand, "cop": self.cop, "force": self.force, "support": self.supports()},
                "info": {"samples": len(self.t), "log rows": int(self.idx[-1] + 1) if len(self.idx) else 0}}


def _hull(pts):
    """Monotone-chain convex hull of 2-D points (counter-clockwise)."""
    pts = sorted(set(pts))
    if len(pts) <= 2:
        return [list(p) for p in pts]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return [list(p) for p in lower[:-1] + upper[:-1]]


def open_view(path: Path, fps: float = 50.0):
    kind = detect(path)
    if kind == "library":
        return LibraryView(path)
    if kind == "grid":
        return GridView(path)
    return RunView(path, fps=fps)


def viewer_js() -> str:
    """meshcat's browser bundle (three.js viewer), inlined in every page."""
    import meshcat

    js = Path(os.path.dirname(meshcat.__file__)) / "viewer" / "dist" / "main.min.js"
    return js.read_text()
