"""The memory server (`memory-server` binary) from Python: `memmo.MemoryClient` against the real
server on a free loopback port, with libraries built by the real planner (`memmo build-library`).

Covers: agreement with the in-process `memmo.Memory` (bit for bit), errors as
`memmo.MemoryServiceError` with the gRPC code, concurrent Python threads, reload under load and
refused corrupt files, overload (only RESOURCE_EXHAUSTED), graceful shutdown with queries in
flight, `memmo query --server`, and Alg. 3's `memmo.accept_memory_proposal`.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import memmo

ROOT = Path(__file__).resolve().parents[2]
MEMMO = str(Path(sys.executable).with_name("memmo"))
TARGETS = [(0.65, 0.45, 0.0), (0.62, 0.12, -0.1), (0.7, 0.33, 0.12), (0.6, 0.5, -0.18), (0.66, 0.2, 0.05)]


def _server_binary():
    """The release binary that `cargo test --release` (run first by scripts/test) builds; built
    here when missing or older than its sources."""
    env = os.environ.get("MEMMO_SERVER_BIN")
    if env:
        return env
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    if not target.is_absolute():
        target = ROOT / target
    exe = target / "release" / "memory-server"
    sources = [p for d in ("memory-server/src", "memory-server/proto", "memory/src") for p in (ROOT / d).rglob("*") if p.is_file()]
    if not exe.exists() or max(p.stat().st_mtime for p in sources) > exe.stat().st_mtime:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "memmo-memory-server", "--bin", "memory-server"], cwd=ROOT, check=True, timeout=1800)
    return str(exe)


@pytest.fixture(scope="module")
def server_bin():
    return _server_binary()


def _build(out, n, seed):
    r = subprocess.run([MEMMO, "build-library", "--model", "talos-arm6", "--n", str(n), "--seed", str(seed), "--out", str(out), "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def libs(tmp_path_factory):
    d = tmp_path_factory.mktemp("server-libs")
    a = _build(d / "arm-a.parquet", 60, 1)
    b = _build(d / "arm-b.parquet", 40, 2)
    corrupt = d / "corrupt.parquet"
    data = a.read_bytes()
    corrupt.write_bytes(data[: len(data) // 2])
    return {"a": a, "b": b, "corrupt": corrupt, "dir": d}


class Server:
    """The binary on port 0; `addr` from its JSON "listening" line."""

    def __init__(self, exe, libraries, *extra):
        args = [exe]
        for lib in libraries:
            args += ["--library", str(lib)]
        args += ["--listen", "127.0.0.1:0", "--metrics", "127.0.0.1:0", *extra]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # drain stderr so a chatty server can never block on a full pipe
        self.log = []
        self._drain = threading.Thread(target=lambda: self.log.extend(iter(self.proc.stderr.readline, "")), daemon=True)
        self._drain.start()
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(timeout=30)
            self._drain.join(timeout=10)
            raise RuntimeError(f"memory-server did not start (exit {self.proc.returncode}): {''.join(self.log)}")
        info = json.loads(line)
        assert info["event"] == "listening"
        self.addr = info["grpc"]
        self.metrics = info["metrics"]

    def terminate(self, timeout=60):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()

    def stderr(self):
        return "".join(self.log)

    def scrape(self):
        import urllib.request

        with urllib.request.urlopen(f"http://{self.metrics}/metrics", timeout=10) as r:
            return r.read().decode()


@pytest.fixture(scope="module")
def server(server_bin, libs):
    s = Server(server_bin, [f"arm={libs['a']}", f"other={libs['b']}"], "--workers", "2", "--queue", "16")
    yield s
    assert s.terminate() == 0


@pytest.fixture(scope="module")
def memory(libs):
    return memmo.Memory.open(str(libs["a"]))


@pytest.fixture(scope="module")
def client(server):
    return memmo.MemoryClient(server.addr)


def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def assert_same(remote, local):
    assert remote.neighbour == local.neighbour
    assert remote.distance == local.distance
    assert remote.cost == local.cost
    assert remote.iterations == local.iterations and remote.converged == local.converged
    assert same_bits(remote.xs, local.xs) and same_bits(remote.us, local.us)
    assert remote.candidates == local.candidates


def test_health_and_info(client, memory, libs):
    h = client.health()
    assert h["status"] == "SERVING" and h["libraries"] == 2 and h["workers"] == 2 and h["queue_capacity"] == 16
    info = client.info()
    assert info["default_library"] == "arm"
    arm = info["libraries"][0]
    assert (arm["name"], arm["model"], arm["nx"], arm["nu"], arm["T"], arm["trajectories"]) == ("arm", "talos-arm6", 12, 6, 100, len(memory))
    assert arm["meta"] == memory.meta
    assert same_bits(arm["x0"], memory.x0)
    assert [lib["name"] for lib in info["libraries"]] == ["arm", "other"]
    assert repr(client) == f"MemoryClient('{client.address}')"


def test_queries_match_the_in_process_memory(client, memory):
    x0 = memory.x0 + 0.01 * np.sin(0.7 * np.arange(12))
    for i, t in enumerate(TARGETS):
        for kw in ({}, {"k": 3}, {"refine_iters": 0}, {"k": 2, "refine_iters": 4, "x0": x0}):
            r = client.query(t, library="arm" if i % 2 else None, **kw)
            assert_same(r, memory.query(t, **kw))
            assert r.library == "arm" and r.generation == 1
            assert same_bits(r.target_world, memory.world_target(t))
            assert r.xs.shape == (101, 12) and r.us.shape == (100, 6)
            assert set(r.timings) == {"lookup_s", "refine_s", "total_s", "queue_s", "server_s", "rpc_s"}
            assert r.timings["rpc_s"] >= r.timings["server_s"] >= r.timings["total_s"] >= 0
    r = client.query(TARGETS[0], diagnostics=True)
    assert same_bits(r.final_hand, memory.hand_position(r.xs[-1]))
    assert r.min_clearance == memory.min_clearance(r.xs)
    assert "MemoryServerResult(library='arm'" in repr(r)


def test_the_other_library_is_served_by_name(client, libs):
    other = memmo.Memory.open(str(libs["b"]))
    r = client.query(TARGETS[1], library="other")
    assert r.library == "other"
    assert_same(r, other.query(TARGETS[1]))


def code_of(f, *a, **kw):
    with pytest.raises(memmo.MemoryServiceError) as e:
        f(*a, **kw)
    assert e.value.message and e.value.code in str(e.value)
    return e.value.code


def test_errors_carry_the_grpc_status(client, memory):
    assert code_of(client.query, [0.6, 0.3]) == "INVALID_ARGUMENT"
    assert code_of(client.query, [0.6, np.nan, 0.0]) == "INVALID_ARGUMENT"
    assert code_of(client.query, [0.6, 0.3, np.inf]) == "INVALID_ARGUMENT"
    assert code_of(client.query, TARGETS[0], x0=np.zeros(5)) == "INVALID_ARGUMENT"
    assert code_of(client.query, TARGETS[0], x0=np.full(12, np.nan)) == "INVALID_ARGUMENT"
    assert code_of(client.query, TARGETS[0], k=1000) == "INVALID_ARGUMENT"
    assert code_of(client.query, TARGETS[0], refine_iters=100000) == "INVALID_ARGUMENT"
    assert code_of(client.query, TARGETS[0], library="nope") == "NOT_FOUND"
    assert code_of(client.reload, "nope") == "NOT_FOUND"
    e = pytest.raises(memmo.MemoryServiceError, client.query, [1, 2])
    assert e.value.code_value == 3
    with pytest.raises(ValueError):
        client.query(TARGETS[0], deadline=-1.0)
    with pytest.raises(ValueError):
        client.query(np.zeros((2, 3)))
    # nothing listens on the port of a stopped server
    assert code_of(memmo.MemoryClient, "127.0.0.1:1") == "UNAVAILABLE"
    assert code_of(memmo.MemoryClient, "not an address at all") in ("INVALID_ARGUMENT", "UNAVAILABLE")
    # and the server still answers correctly
    assert_same(client.query(TARGETS[2]), memory.query(TARGETS[2]))


def test_concurrent_python_threads(client, memory):
    jobs = [(TARGETS[i % 5], 1 + i % 3) for i in range(24)]

    def run(job):
        t, k = job
        return client.query(t, k=k)

    with ThreadPoolExecutor(max_workers=8) as pool:
        results = list(pool.map(run, jobs))
    for (t, k), r in zip(jobs, results):
        assert_same(r, memory.query(t, k=k))


def test_reload_under_load_and_refused_files(server_bin, libs):
    s = Server(server_bin, [f"arm={libs['a']}"], "--workers", "2", "--queue", "16")
    try:
        c = memmo.MemoryClient(s.addr)
        stop = threading.Event()
        errors, gens = [], set()

        def load(i):
            n = 0
            while not stop.is_set() and n < 300:
                try:
                    gens.add(c.query(TARGETS[(i + n) % 5]).generation)
                except Exception as e:  # noqa: BLE001 - any failure is a test failure
                    errors.append(repr(e))
                n += 1

        threads = [threading.Thread(target=load, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        time.sleep(0.05)
        assert c.reload()["generation"] == 2
        r = c.reload("arm", str(libs["b"]))
        assert (r["generation"], r["path"]) == (3, str(libs["b"]))
        for bad, code in ((libs["corrupt"], "INVALID_ARGUMENT"), (libs["dir"] / "missing.parquet", "NOT_FOUND")):
            with pytest.raises(memmo.MemoryServiceError) as e:
                c.reload("arm", str(bad))
            assert e.value.code == code and "keeps serving generation 3" in e.value.message
        time.sleep(0.05)
        stop.set()
        for t in threads:
            t.join(timeout=120)
        assert not errors, errors
        assert 1 in gens and 3 in gens, gens
        assert c.info()["libraries"][0]["generation"] == 3
        assert_same(c.query(TARGETS[3]), memmo.Memory.open(str(libs["b"])).query(TARGETS[3]))
        text = s.scrape()
        assert 'memmo_reloads_total{library="arm",result="ok"} 2' in text
        assert 'memmo_reloads_total{library="arm",result="refused"} 2' in text
    finally:
        assert s.terminate() == 0


def test_corrupt_library_at_start_up(server_bin, libs):
    with pytest.raises(RuntimeError, match="corrupt.parquet"):
        Server(server_bin, [libs["a"], libs["corrupt"]])


def test_overload_answers_resource_exhausted_only(server_bin, libs):
    s = Server(server_bin, [libs["a"]], "--workers", "1", "--queue", "1")
    try:
        c = memmo.MemoryClient(s.addr)

        def run(i):
            try:
                c.query(TARGETS[i % 5], refine_iters=60)
                return "OK"
            except memmo.MemoryServiceError as e:
                return e.code

        with ThreadPoolExecutor(max_workers=16) as pool:
            codes = list(pool.map(run, range(16)))
        assert set(codes) <= {"OK", "RESOURCE_EXHAUSTED"}, codes
        assert "OK" in codes and "RESOURCE_EXHAUSTED" in codes, codes
        assert c.health()["status"] == "SERVING"
    finally:
        assert s.terminate() == 0


def test_sigterm_lets_in_flight_queries_finish(server_bin, libs, memory):
    s = Server(server_bin, [libs["a"]], "--workers", "1", "--queue", "8")
    c = memmo.MemoryClient(s.addr)
    results = {}

    def run(i):
        try:
            results[i] = c.query(TARGETS[i], refine_iters=40)
        except Exception as e:  # noqa: BLE001
            results[i] = e

    threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    probe = memmo.MemoryClient(s.addr)
    for _ in range(1000):
        h = probe.health()
        if h["busy_workers"] + h["queue_depth"] >= 4:
            break
        time.sleep(0.002)
    assert s.terminate() == 0
    for t in threads:
        t.join(timeout=60)
    for i in range(4):
        assert not isinstance(results[i], Exception), results[i]
        assert_same(results[i], memory.query(TARGETS[i], refine_iters=40))
    with pytest.raises(memmo.MemoryServiceError) as e:
        memmo.MemoryClient(s.addr)
    assert e.value.code == "UNAVAILABLE"


def test_cli_query_server(server, libs):
    def cli(*args):
        r = subprocess.run([MEMMO, "query", *args], capture_output=True, text=True, timeout=120)
        return r.returncode, r.stdout, r.stderr

    common = ["--target", "0.65,0.45,0.0", "--k", "2"]
    code, out, err = cli("--server", server.addr, *common)
    assert code == 0, err
    remote = json.loads(out)
    code, out, err = cli("--library", str(libs["a"]), *common)
    assert code == 0, err
    local = json.loads(out)
    for key in ("model", "target", "target_world", "k", "refine_iters", "neighbour", "distance", "neighbour_theta", "cost", "iterations",
                "converged", "stop", "ffeas", "final_hand", "final_hand_distance", "min_clearance", "candidates", "xs_shape", "us_shape"):
        assert remote[key] == local[key], key
    assert remote["library"] == "arm" and remote["server"] == server.addr and remote["generation"] == 1
    assert set(local["timings"]) <= set(remote["timings"])
    code, out, _ = cli("--server", server.addr, "--library-name", "other", "--target", "0.6,0.2,0.0", "--full")
    assert code == 0 and json.loads(out)["library"] == "other" and len(json.loads(out)["xs"]) == 101
    code, _, err = cli("--server", server.addr, "--library-name", "nope", "--target", "0.6,0.2,0.0")
    assert code == 1 and "NOT_FOUND" in err
    code, _, err = cli("--server", "127.0.0.1:1", "--target", "0.6,0.2,0.0")
    assert code == 1 and "UNAVAILABLE" in err
    code, _, err = cli("--target", "0.6,0.2,0.0")
    assert code == 2
    code, _, err = cli("--library-name", "arm", "--library", str(libs["a"]), "--target", "0.6,0.2,0.0")
    assert code == 2


def test_alg3_acceptance_against_the_server(client, memory):
    accepted = 0
    for t in TARGETS:
        world = memory.world_target(t)
        ocp = memmo.ocp.avoid(robot="talos-arm6", target=tuple(world))
        solver = memmo.SolverFDDP(ocp.problem)
        # the MPC's current solution: a few iterations from the static warm start
        solver.solve(ocp.xs, ocp.us, 3)
        cur_xs, cur_us = np.array(solver.xs), np.array(solver.us)
        proposal = client.query(t, x0=ocp.x0)
        d = memmo.accept_memory_proposal(solver, proposal)
        # the rule by hand: shift, x[0] = measured state, costs under the MPC's problem
        sx = np.vstack([cur_xs[1:], cur_xs[-1:]])
        su = np.vstack([cur_us[1:], cur_us[-1:]])
        sx[0] = ocp.x0
        px = proposal.xs.copy()
        px[0] = ocp.x0
        problem = solver.problem
        assert d.current_cost == problem.calc(sx, su)
        assert d.memory_cost == problem.calc(px, proposal.us)
        assert d.accepted == (d.memory_cost < d.current_cost)
        assert same_bits(d.xs, px if d.accepted else sx) and same_bits(d.us, proposal.us if d.accepted else su)
        # the ShootingProblem form with an explicit current solution decides the same
        d2 = memmo.accept_memory_proposal(problem, (proposal.xs, proposal.us), xs=cur_xs, us=cur_us)
        assert (d2.accepted, d2.memory_cost, d2.current_cost) == (d.accepted, d.memory_cost, d.current_cost)
        accepted += d.accepted
        solver.solve(d.xs, d.us, 1)
        assert np.isfinite(solver.cost)
    assert accepted >= 1
    with pytest.raises(TypeError):
        memmo.accept_memory_proposal(solver, 42)
    with pytest.raises(ValueError):
        memmo.accept_memory_proposal(solver, (np.zeros((5, 12)), np.zeros((4, 6))))
    with pytest.raises(ValueError):
        memmo.accept_memory_proposal(problem, proposal)


def test_a_token_protected_server_from_python(server_bin, libs, tmp_path):
    """`--token-file`: a Python client with the token (or its file) is answered, one without it
    or with another gets UNAUTHENTICATED; bad client options are one-line errors."""
    tok = tmp_path / "token"
    tok.write_text("s3cret-token\n")
    s = Server(server_bin, [f"arm={libs['a']}"], "--token-file", str(tok), "--workers", "1")
    try:
        for c in (memmo.MemoryClient(s.addr, token="s3cret-token"), memmo.MemoryClient(s.addr, token_file=str(tok), timeout=20.0)):
            r = c.query([0.65, 0.45, 0.0])
            assert np.isfinite(r.cost) and r.xs.shape[0] == 101
        for c in (memmo.MemoryClient(s.addr), memmo.MemoryClient(s.addr, token="wrong")):
            with pytest.raises(memmo.MemoryServiceError) as e:
                c.query([0.65, 0.45, 0.0])
            assert e.value.code == "UNAUTHENTICATED"
        for kw in ({"token": "a b"}, {"token": ""}, {"token": "x", "token_file": str(tok)}, {"token_file": str(tmp_path / "missing")}, {"timeout": 0.0}):
            with pytest.raises(ValueError):
                memmo.MemoryClient(s.addr, **kw)
    finally:
        assert s.terminate() == 0
