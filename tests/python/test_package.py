"""memmo as a package people install (issue 17): the wheel built from `python/` (reusing the
`target/` of scripts/setup's `maturin develop --release`: same profile and features, so only the
wheel is packed), installed into a fresh virtual environment without the system's site
packages, brings `import memmo`, the `memmo` command and every runtime dependency; from there
`memmo model talos-arm6` and a 10-task library run, and `memory-server` installed next to it by
`cargo install --path memory-server` serves that library to `memmo.MemoryClient`."""

import os
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(sys.prefix)


def pins(path):
    out = {}
    for line in (ROOT / path).read_text().splitlines():
        line = line.split("#")[0].strip()
        if "==" in line:
            name, ver = line.split("==")
            out[name.strip().lower().replace("_", "-")] = ver.strip()
    return out


def test_declared_ranges_hold_the_pins():
    """Every dependency of python/pyproject.toml admits the version requirements.txt pins, and
    every runtime package the code imports is declared."""
    meta = tomllib.loads((ROOT / "python" / "pyproject.toml").read_text())["project"]
    pinned = pins("requirements.txt")
    runtime = [Requirement(r) for r in meta["dependencies"]]
    test = [Requirement(r) for r in meta["optional-dependencies"]["test"]]
    extras = [Requirement(r) for group, rs in meta["optional-dependencies"].items() if group != "test" for r in rs]
    assert {r.name.lower() for r in extras} == {"ray"}, "the optional features: ray (build-library --ray)"
    transitive = pins("constraints.txt")
    for r in runtime + test + extras:
        name = r.name.lower()
        ver = pinned.get(name) or transitive.get(name)
        assert ver is not None, f"{name} is declared but pinned nowhere"
        assert r.specifier.contains(ver), f"{name}{r.specifier} does not admit the pin {ver}"
    names = {r.name.lower() for r in runtime}
    assert {"numpy", "ompl", "example-robot-data", "matplotlib", "mujoco", "pyarrow", "highspy", "meshcat"} <= names
    assert {"pin", "crocoddyl", "coal", "python-fcl", "pytest", "pandas", "polars"} <= {r.name.lower() for r in test}
    # the test-only tools stay out of the runtime dependencies; everything else pinned is declared
    assert not names & {"pin", "crocoddyl", "coal", "python-fcl", "pytest", "pandas", "polars"}
    # + the build and lint tools (cmeel-eigen: the headers the planner's Coal shim compiles against)
    declared = names | {r.name.lower() for r in test + extras} | {"maturin", "ruff", "cmeel-eigen"}
    assert set(pinned) <= declared, f"pinned but not declared: {sorted(set(pinned) - declared)}"


def run(cmd, env=None, cwd=None, timeout=900):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)
    assert r.returncode == 0, f"{cmd}: {r.stderr[-2000:]}"
    return r


def clean_env(fresh):
    """The environment of a user of the fresh venv: nothing pointing into this repository."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("MEMMO_", "VIRTUAL_ENV", "PYTHON", "CONDA", "CARGO_TARGET"))}
    env["PATH"] = f"{fresh / 'bin'}:{env.get('PATH', '')}".replace(f"{VENV / 'bin'}:", "")
    env["VIRTUAL_ENV"] = str(fresh)
    return env


def test_the_wheel_installs_and_runs_in_a_fresh_venv(tmp_path):
    t0 = time.monotonic()
    wheels = tmp_path / "wheels"
    build_env = dict(os.environ, VIRTUAL_ENV=str(VENV), PATH=f"{VENV / 'bin'}:{os.environ['PATH']}")
    build_env.pop("CARGO_TARGET_DIR", None)  # the workspace's target/, as scripts/setup built it
    run([VENV / "bin" / "maturin", "build", "--release", "-q", "-m", ROOT / "python" / "Cargo.toml",
         "--auditwheel", "skip", "-o", wheels], env=build_env, cwd=ROOT, timeout=3600)
    (wheel,) = wheels.glob("memmo-*.whl")
    t_build = time.monotonic() - t0

    fresh = tmp_path / "venv"
    run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", fresh])
    cfg = (fresh / "pyvenv.cfg").read_text()
    assert "include-system-site-packages = false" in cfg
    env = clean_env(fresh)
    py = fresh / "bin" / "python"
    # the pins as constraints: pip takes the same (cached) wheels as the project's .venv
    run([py, "-m", "pip", "install", "-q", f"{wheel}", "-c", ROOT / "requirements.txt", "-c", ROOT / "constraints.txt"],
        env=env, cwd=tmp_path, timeout=1800)
    t_install = time.monotonic() - t0 - t_build

    work = tmp_path / "work"
    work.mkdir()
    # the package, its dependencies and the extension's libmujoco all come from the fresh venv
    probe = run([py, "-c", "import memmo, memmo.view, mujoco, ompl, matplotlib, pyarrow, highspy, meshcat\n"
                 "print(memmo.__file__); print(memmo.robot_data_dir())\n"
                 "print([l.split()[-1] for l in open('/proc/self/maps') if 'libmujoco' in l][0])"],
                env=env, cwd=work).stdout.split()
    for p in probe:
        assert p.startswith(str(fresh)), f"{p} is not in the fresh venv"
    out = run([fresh / "bin" / "memmo", "model", "talos-arm6"], env=env, cwd=work).stdout
    assert "model talos-arm6" in out and "6 / 6 / 6" in out
    lib = work / "lib.parquet"
    out = run([fresh / "bin" / "memmo", "build-library", "--model", "talos-arm6", "--n", 10, "--seed", 1, "--out", lib, "--no-progress"],
              env=env, cwd=work).stdout
    n_ok = run([py, "-c", f"import memmo; l = memmo.Library.open({str(lib)!r}); print(len(l.ids), l.n_ok)"], env=env, cwd=work).stdout.split()
    assert int(n_ok[1]) == 10 and "10 trajectories (10 asked for)" in out, out
    t_run = time.monotonic() - t0 - t_build - t_install

    # memory-server next to it: cargo install from the repository (the same target/ again)
    cargo_env = dict(os.environ)
    cargo_env.pop("CARGO_TARGET_DIR", None)
    cargo_env["CARGO_TARGET_DIR"] = str(ROOT / "target")
    run(["cargo", "install", "--path", ROOT / "memory-server", "--locked", "--root", fresh, "--bin", "memory-server", "-q"],
        env=cargo_env, cwd=ROOT, timeout=3600)
    server = fresh / "bin" / "memory-server"
    assert server.is_file()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([server, "--library", f"arm={lib}", "--listen", f"127.0.0.1:{port}", "--workers", "1"],
                            env=env, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        code = ("import memmo, time\n"
                f"c = memmo.MemoryClient('127.0.0.1:{port}')\n"
                "for _ in range(100):\n"
                "    try:\n        c.health(); break\n"
                "    except memmo.MemoryServiceError:\n        time.sleep(0.1)\n"
                "r = c.query([0.65, 0.45, 0.0], k=1, refine_iters=1)\nprint(r.xs.shape)")
        out = run([py, "-c", code], env=env, cwd=work, timeout=120).stdout
        assert out.strip() == "(101, 12)"
    finally:
        proc.terminate()
        proc.wait(20)
    t_server = time.monotonic() - t0 - t_build - t_install - t_run
    print(f"\npackage test: wheel {t_build:.0f} s, venv + install {t_install:.0f} s, model + library {t_run:.0f} s, "
          f"memory-server {t_server:.0f} s")
