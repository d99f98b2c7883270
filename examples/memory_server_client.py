"""Ask a running memory server from Python (thesis Fig. 7.2): the memory as its own process beside
the controller, and Alg. 3's acceptance rule on its answer.

    memory-server --library arm=out/library/talos-arm6-avoid.parquet --listen 127.0.0.1:50051 &
    python examples/memory_server_client.py --server 127.0.0.1:50051

Without --server the example builds a small library, starts `memory-server` on a free port itself
(from PATH, e.g. .venv/bin, or target/release) and stops it at the end (--short: what the tests run).
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import memmo

short = "--short" in sys.argv or bool(os.environ.get("MEMMO_EXAMPLES_SHORT"))
address = sys.argv[sys.argv.index("--server") + 1] if "--server" in sys.argv else None
server = None
if address is None:
    exe = shutil.which("memory-server") or str(Path(__file__).resolve().parents[1] / "target" / "release" / "memory-server")
    library = Path(tempfile.mkdtemp(prefix="memmo-example-")) / "arm6.parquet"
    memmo.build_library("talos-arm6", str(library), n=60 if short else 1000, workers=2)
    # port 0: the server picks a free port and says which on its first stdout line (JSON)
    server = subprocess.Popen([exe, "--library", f"arm={library}", "--listen", "127.0.0.1:0", "--workers", "2"],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    address = json.loads(server.stdout.readline())["grpc"]

try:
    client = memmo.MemoryClient(address)
    print("health:", client.health())
    info = client.info()
    print("libraries:", [(lib["name"], lib["trajectories"]) for lib in info["libraries"]] if "libraries" in info else info)

    # One MPC cycle's question: the measured state and the current target. The answer is the
    # nearest library trajectory refined by FDDP for this target (numpy xs, us; cost; timings).
    target = np.array([0.65, 0.2, 0.05])
    ocp = memmo.ocp.avoid(robot="talos-arm6", target=tuple(target))
    solver = memmo.SolverFDDP(ocp.problem)
    solver.solve(ocp.xs, ocp.us, 3)                 # the MPC's current solution (a few iterations)
    r = client.query(target, x0=ocp.x0, k=1, refine_iters=2, deadline=5.0)
    print(f"answer: neighbour #{r.neighbour} at {r.distance:.3f}, cost {r.cost:.3f}, xs {r.xs.shape}, "
          f"server time {sum(r.timings.values()) * 1e3:.1f} ms")

    # Alg. 3: take the proposal only if its cost under the MPC's current problem (first state =
    # the measured one) is lower than the shifted current solution's.
    d = memmo.accept_memory_proposal(solver, r)
    print(f"accepted {d.accepted}: memory cost {d.memory_cost:.3f} vs current {d.current_cost:.3f}")
    solver.solve(d.xs, d.us, 1, False)              # the MPC's next iteration from the chosen warm start
    print(f"after one MPC iteration: cost {solver.cost:.3f}")
finally:
    if server is not None:
        server.terminate()
        server.wait(30)
