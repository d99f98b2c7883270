"""`memmo view` (issue 17) in a real browser: the command serves a library, a grid and closed-loop
runs on 127.0.0.1; Debian's headless Chromium (WebGL on SwiftShader, driven through the DevTools
protocol by memmo.view.browser) opens each page, waits for the scene and takes screenshots. The
checks: the robot's meshes are drawn (inside the robot's projected box, the pixels differ from the
same frame with the robot hidden), moving the time slider changes the picture, the page's controls
do what they say (nearest trajectory, grid cell re-solved, summary shown), the exported page works
from file:// alone, and bad input is a one-line `memmo:` error. Screenshots go to out/view/."""

import io
import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

import memmo
import memmo.view
from memmo.view.browser import Browser

ROOT = Path(__file__).resolve().parents[2]
MEMMO = str(Path(sys.executable).with_name("memmo"))
SHOTS = ROOT / "out" / "view"


def memmo_cli(*args, timeout=600):
    return subprocess.run([MEMMO, *map(str, args)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A 40-task arm6 library, a 3 x 3 grid on it, a 1 s avoid run with memory, a 2-step walk."""
    d = tmp_path_factory.mktemp("view")
    lib = d / "arm6.parquet"
    r = memmo_cli("build-library", "--model", "talos-arm6", "--n", 40, "--seed", 0, "--out", lib, "--no-progress")
    assert r.returncode == 0, r.stderr
    memmo.run_grid(str(lib), str(d / "grid"), y="0.1:0.5:3", z="-0.2:0.2:3", plot=False)
    memmo.run_mpc("avoid", d / "run", model="talos-arm6", memory=str(lib), latency="fixed:3", memory_latency="fixed:10",
                  duration=1.0, plot=False)
    memmo.run_walk(d / "walk", gait="1", steps=2, latency="fixed:20", plot=False)
    return {"lib": lib, "grid": d / "grid", "run": d / "run", "walk": d / "walk", "dir": d}


class Served:
    """`memmo view PATH --port 0` as a subprocess; .url once it listens."""

    def __init__(self, path):
        self.proc = subprocess.Popen([MEMMO, "view", str(path), "--port", "0"], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        if not m:
            self.proc.kill()
            raise AssertionError(f"memmo view did not start: {line!r} {self.proc.stderr.read()}")
        self.url = m.group(1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        self.proc.wait(10)


def png(b):
    return np.asarray(Image.open(io.BytesIO(b)).convert("RGB")).astype(int)


def box_of(browser):
    b = browser.eval("window.memmo.robotScreenBox()")
    c = b["canvas"]
    x0, x1 = max(int(b["x0"]), int(c["x"])), min(int(b["x1"]) + 1, int(c["x"] + c["w"]))
    y0, y1 = max(int(b["y0"]), int(c["y"])), min(int(b["y1"]) + 1, int(c["y"] + c["h"]))
    assert x1 - x0 > 40 and y1 - y0 > 80, f"the robot's projected box is too small or off screen: {b}"
    return x0, y0, x1, y1


def changed(a, b, box=None):
    """Fraction of pixels (inside box) whose colour differs by more than 24 in some channel."""
    if box is not None:
        x0, y0, x1, y1 = box
        a, b = a[y0:y1, x0:x1], b[y0:y1, x0:x1]
    return float((np.abs(a - b).max(axis=2) > 24).mean())


def snap(browser, name=None):
    browser.eval("window.memmo.rendered()")
    raw = browser.screenshot()
    if name:
        SHOTS.mkdir(parents=True, exist_ok=True)
        (SHOTS / name).write_bytes(raw)
    return png(raw)


def check_robot_drawn_and_slider(browser, name):
    """The robot is drawn where it should be, and the time slider moves it."""
    browser.wait("window.memmo && window.memmo.ready", timeout=120)
    n = browser.eval("window.memmo.nSamples()")
    assert n > 10
    first = snap(browser, f"{name}.png")
    box = box_of(browser)
    browser.eval("window.memmo.setRobotVisible(false)")
    empty = snap(browser)
    browser.eval("window.memmo.setRobotVisible(true)")
    inside = changed(first, empty, box)
    H, W = first.shape[:2]
    outside_mask = np.ones((H, W), bool)
    outside_mask[box[1]:box[3], box[0]:box[2]] = False
    outside = float((np.abs(first - empty).max(axis=2) > 24)[outside_mask].mean())
    assert inside > 0.15, f"only {inside:.1%} of the robot's box differs from the background"
    assert outside < 0.01, f"{outside:.1%} of the picture outside the robot's box changed with the robot"
    # the time slider, as a user drags it: its value set and an input event
    browser.eval(f"(() => {{ const s = document.getElementById('time'); s.value = {n - 1}; "
                 "s.dispatchEvent(new Event('input')); return s.value; })()")
    assert browser.eval("document.getElementById('clock').textContent") != "t = 0.00 s"
    last = snap(browser, f"{name}-end.png")
    moved = changed(first, last)
    assert moved > 0.002, f"moving the time slider changed {moved:.2%} of the picture"
    return first, last


def test_library_in_chromium(data):
    lib = memmo.Library.open(str(data["lib"]))
    ids, thetas = lib.thetas()
    with Served(data["lib"]) as s, Browser() as b:
        b.open(s.url)
        check_robot_drawn_and_slider(b, "library")
        n_failed = len(lib.ids) - lib.n_ok
        assert b.eval("document.getElementById('failed').textContent.split('\\n').filter(x => x).length") == n_failed
        # nearest trajectory to a typed target, against the library's own thetas
        goal = np.array([0.62, 0.42, 0.05])
        want = int(ids[int(np.argmin(np.linalg.norm(np.asarray(thetas) - goal, axis=1)))])
        b.eval("document.getElementById('target').value = '0.62, 0.42, 0.05'; document.getElementById('nearest').click()")
        b.wait("document.getElementById('status').textContent.startsWith('nearest')", timeout=30)
        assert int(b.eval("document.getElementById('traj').value")) == want
        assert f"#{want}" in b.eval("document.getElementById('status').textContent")
        # choosing an id in the list plays that trajectory: the slider restarts at 0 over 101 knots
        other = next(i for i in ids if int(i) != want)
        b.eval(f"(() => {{ const s = document.getElementById('traj'); s.value = '{int(other)}'; s.dispatchEvent(new Event('change')); }})()")
        b.wait(f"document.getElementById('traj').value === '{int(other)}' && window.memmo.nSamples() === 101", timeout=30)


def test_closed_loop_run_in_chromium(data):
    with Served(data["run"]) as s, Browser() as b:
        b.open(s.url)
        check_robot_drawn_and_slider(b, "run")
        summary = json.loads((data["run"] / "summary.json").read_text())
        panel = b.eval("document.getElementById('info').textContent")
        assert "hand_rms_error_m" in panel and f"{summary['hand_rms_error_m']:.4g}"[:5] in panel
        # the target and the pole are drawn
        assert b.eval("viewer.scene_tree.find(['overlay','target','<object>']).object.visible")
        assert b.eval("!!viewer.scene_tree.find(['overlay','pole','<object>']).object.geometry")
        # playback at real speed: 0.5 s of wall time moves the clock by about 0.5 s of simulated time
        b.eval("window.memmo.setSample(0); document.getElementById('speed').value = '1'; document.getElementById('play').click()")
        time.sleep(0.5)
        t = float(b.eval("document.getElementById('clock').textContent").split()[2])
        assert 0.2 < t < 1.0, t


def test_walking_run_draws_contact_forces_and_support_polygon(data):
    log = pq.read_table(data["walk"] / "log.parquet")
    force = np.asarray(log.column("feet_force").combine_chunks().flatten().to_numpy()).reshape(-1, 6)
    with Served(data["walk"]) as s, Browser() as b:
        b.open(s.url)
        check_robot_drawn_and_slider(b, "walk")
        t = np.asarray(log.column("t").to_numpy())
        times = b.eval("DATA.run.t")
        for k in (0, len(times) // 2):
            b.eval(f"window.memmo.setSample({k})")
            row = int(np.argmin(np.abs(t - times[k])))
            for foot in range(2):
                want = bool(force[row, 3 * foot + 2] > 1.0)
                assert b.eval(f"viewer.scene_tree.find(['overlay','force{foot}','<object>']).object.visible") == want
            # the support polygon: 4 corners per foot in contact (one foot: a 20 x 10 cm rectangle)
            n_contact = int((force[row, [2, 5]] > 1.0).sum())
            corners = b.eval(f"DATA.run.support[{k}].length")
            assert (corners == 4) if n_contact == 1 else (corners >= 4 if n_contact == 2 else corners == 0)


def test_grid_click_resolves_the_cell(data):
    rows = pq.read_table(data["grid"] / "grid.parquet").to_pylist()
    with Served(data["grid"]) as s, Browser() as b:
        b.open(s.url)
        b.wait("window.memmo && window.memmo.ready", timeout=120)
        snap(b, "grid.png")
        b.eval("document.getElementById('method').value = 'memory'; document.getElementById('method').dispatchEvent(new Event('change'))")
        # first a click on a target in the 3-D scene, before anything else has moved the scene (the points' matrixWorld
        # is then still stale in meshcat): the bottom-left target (smallest y and z)
        ymin, zmin = min(r["y"] for r in rows), min(r["z"] for r in rows)
        low = next(r for r in rows if r["method"] == "memory" and r["y"] == ymin and r["z"] == zmin)
        # where the target is drawn: meshcat's z-up world is three.js' (x, z, -y); not the points' own matrixWorld,
        # which meshcat may leave stale (a pick through it would miss what the user sees)
        x, y = b.eval(f"(() => {{ const v = new THREE.Vector3({low['x']}, {low['z']}, {-low['y']}).project(viewer.camera); "
                      "const r = viewer.renderer.domElement.getBoundingClientRect(); "
                      "return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height]; })()")
        for ev in ("mousePressed", "mouseReleased"):
            b.call("Input.dispatchMouseEvent", type=ev, x=x, y=y, button="left", clickCount=1)
        b.wait(f"document.getElementById('status').textContent.startsWith('target {low['target']} ')", timeout=120)
        b.wait("document.getElementById('status').textContent.includes('re-solved')", timeout=120)
        msg = b.eval("document.getElementById('status').textContent")
        assert f"(the grid recorded {low['iterations']})" in msg, msg

        # a real click on the top-right cell of the 3 x 3 heatmap (largest y, largest z)
        r = b.eval("(() => { const r = document.getElementById('heat').getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()")
        x, y = r[0] + r[2] * 5 / 6, r[1] + r[3] / 6
        for ev in ("mousePressed", "mouseReleased"):
            b.call("Input.dispatchMouseEvent", type=ev, x=x, y=y, button="left", clickCount=1)
        ymax, zmax = max(r["y"] for r in rows), max(r["z"] for r in rows)
        cell = next(r for r in rows if r["method"] == "memory" and r["y"] == ymax and r["z"] == zmax)
        b.wait(f"(s => s.startsWith('target {cell['target']} ') && s.includes('re-solved'))"
               "(document.getElementById('status').textContent)", timeout=120)
        msg = b.eval("document.getElementById('status').textContent")
        m = re.search(r"re-solved in (\d+) iterations \(the grid recorded (\d+)\)", msg)
        assert m and int(m.group(2)) == cell["iterations"], msg
        assert abs(int(m.group(1)) - cell["iterations"]) <= 2, msg  # the same warm start, solved again
        assert b.eval("window.memmo.nSamples()") == 101


def test_exported_page_is_self_contained(data, tmp_path):
    out = tmp_path / "run.html"
    r = memmo_cli("view", data["run"], "--export", out)
    assert r.returncode == 0, r.stderr
    html = out.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']https?:""", html), "the exported page loads something from the network"
    with Browser() as b:
        b.open(out.as_uri())
        check_robot_drawn_and_slider(b, "run-exported")
    lib_html = tmp_path / "lib.html"
    assert memmo_cli("view", data["lib"], "--export", lib_html, "--embed", 5).returncode == 0
    with Browser() as b:
        b.open(lib_html.as_uri())
        b.wait("window.memmo && window.memmo.ready", timeout=120)
        assert b.eval("Object.keys(DATA.embedded).length") == 5


def _one_line_error(r, *words):
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("memmo: "), r.stderr
    for w in words:
        assert w in lines[0], r.stderr


def test_bad_input_is_a_one_line_error(data, tmp_path):
    _one_line_error(memmo_cli("view", tmp_path / "nothing.parquet"), "no such file")
    (tmp_path / "empty").mkdir()
    _one_line_error(memmo_cli("view", tmp_path / "empty"), "none of a library file, a grid folder")
    (tmp_path / "notes.txt").write_text("x")
    _one_line_error(memmo_cli("view", tmp_path / "notes.txt"), "neither a library")
    (tmp_path / "bad.parquet").write_bytes(b"PAR1 not really")
    _one_line_error(memmo_cli("view", tmp_path / "bad.parquet"), "not a readable library")
    _one_line_error(memmo_cli("view", data["lib"], "--port", "70000"), "out of 0..65535")
    _one_line_error(memmo_cli("view", data["lib"], "--export", tmp_path / "no" / "such" / "x.html"), "does not exist")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        _one_line_error(memmo_cli("view", data["lib"], "--port", port), f"port {port}", "in use")
    with pytest.raises(memmo.view.ViewError, match="none of"):
        memmo.view.page(tmp_path / "empty")
