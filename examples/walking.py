"""One walking run in closed loop (thesis Ch. 5, Alg. 2): gait 1 of Table 5.3 on talos-legs14, the
walking MPC receding with the contact schedule, on the MuJoCo plant.

    python examples/walking.py [--short] [--out DIR]
    memmo view DIR                          # the robot, the sole forces and the support polygon

Same as `memmo walk --gait 1 --steps 6 --out DIR`; the folder holds log.parquet, summary.json and
feet.png, cop.png, timing.png, forces.png.
"""

import os
import sys
import tempfile
from pathlib import Path

import memmo

short = "--short" in sys.argv or bool(os.environ.get("MEMMO_EXAMPLES_SHORT"))
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else Path(tempfile.mkdtemp(prefix="memmo-example-")) / "walk"

s = memmo.run_walk(out, gait="1", steps=2 if short else 6, latency="measured", plot=True)
print(f"walked {s['steps_completed']} of {s['steps_planned']} steps, CoM travel {s['com_travel_m']:.2f} m, fell {s['fell']}, "
      f"CoP inside the soles {s['cop_inside_fraction']:.1%} of the time, MPC {s['mpc_rate_hz']:.0f} Hz")
print("figures:", ", ".join(sorted(p.name for p in out.glob("*.png"))), "in", out)
