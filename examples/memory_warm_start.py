"""The memory of motion against the static warm start on one target behind the pole (thesis
Sec. 7.4.1): build a library of reaching motions around the pole, then solve the `avoid` OCP for a
new target from both warm starts.

    python examples/memory_warm_start.py [--short] [--out DIR]
"""

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

import memmo

short = "--short" in sys.argv or bool(os.environ.get("MEMMO_EXAMPLES_SHORT"))
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else Path(tempfile.mkdtemp(prefix="memmo-example-"))
out.mkdir(parents=True, exist_ok=True)

# 1. The library: the constrained planner (OMPL) plans reaching tasks of the arm around the pole at
#    (0.6, 0.3), each stored with its trajectory (datasets/FORMAT.md). Like `memmo build-library`;
#    a library that is already there is resumed, not redone.
#    The arm starts forward, left of the pole (the README's arm-forward start), where the static
#    warm start tends to stay stuck in front of the pole.
start = [0.0, 0.0068, -1.07, 1.01, -1.76, -0.33]
library = out / "arm6-avoid-forward.parquet"
memmo.build_library("talos-arm6", str(library), n=200 if short else 1000, workers=2, start=start)
lib = memmo.Library.open(str(library))
print(f"library: {lib.n_ok} trajectories of {len(lib.ids)} tasks")

# 2. The memory: a K-D tree over the tasks' targets and the library's own avoid OCP.
memory = memmo.Memory.open(str(library))
target = np.array([0.65, 0.15, -0.05])   # across the pole from where the hand starts

# The static warm start (x0 and the gravity torque repeated), solved up to 100 iterations.
static = memory.solve_static(target, maxiter=100)
# The memory warm start: the nearest library trajectory, refined by 2 FDDP iterations for this
# target, then solved on (the memory's `refine` continues from any warm start).
first = memory.query(target, k=1, refine_iters=2)
mem = memory.refine(target, first.xs, first.us, iters=98)

model = memmo.load_model("talos-arm6")
data = model.create_data()


def hand_at_end(xs):
    memmo.frames_forward_kinematics(model, data, np.asarray(xs)[-1][: model.nq])
    return memmo.frame_placement(model, data, model.frame_id("gripper_left_joint"))[:3, 3]


print(f"nearest library task: #{first.neighbour}, {first.distance:.3f} away")
for name, r, iters in (("static", static, static.iterations), ("memory", mem, 2 + mem.iterations)):
    end = hand_at_end(r.xs)
    print(f"{name:7s} iterations {iters:3d}  converged {r.converged!s:5s}  cost {r.cost:8.3f}  "
          f"hand-target {np.linalg.norm(end - target):.3f} m  pole clearance {memory.min_clearance(r.xs):+.3f} m")
