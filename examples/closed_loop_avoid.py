"""The obstacle MPC in closed loop on the MuJoCo plant, with the memory of motion (thesis Sec. 7.4.2,
Alg. 3): the arm reaches targets around the pole, the memory proposes warm starts at 10 Hz.

    python examples/closed_loop_avoid.py [--short] [--out DIR]
    memmo view DIR/with-memory               # then watch it in the browser

Same as `memmo mpc avoid --model talos-arm6 --memory LIB --out DIR`; each run folder holds
log.parquet, cycles.parquet, memory.parquet, summary.json and the figures joints.png,
tracking.png, cost.png.
"""

import os
import sys
import tempfile
from pathlib import Path

import memmo

short = "--short" in sys.argv or bool(os.environ.get("MEMMO_EXAMPLES_SHORT"))
out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else Path(tempfile.mkdtemp(prefix="memmo-example-"))
out.mkdir(parents=True, exist_ok=True)

library = out / "arm6-avoid.parquet"
memmo.build_library("talos-arm6", str(library), n=100 if short else 1000, workers=2)

runs = {}
for name, memory in (("with-memory", str(library)), ("no-memory", None)):
    # latency="measured": the robot feels each solve's wall time; "fixed:MS" makes runs repeatable.
    runs[name] = memmo.run_mpc("avoid", out / name, model="talos-arm6", memory=memory,
                               duration=2.0 if short else None, latency="measured", plot=True)

for name, s in runs.items():
    print(f"{name:12s} hand RMS error {s['hand_rms_error_m']:.3f} m, min clearance {s['min_clearance_m']:+.3f} m, "
          f"pole contacts {s['arm_pole_contacts']}, MPC {s['mpc_rate_hz']:.0f} Hz, "
          f"memory answers {s.get('memory_answers')} (accepted {s.get('memory_accepted')})")
    print("   figures:", ", ".join(sorted(p.name for p in (out / name).glob("*.png"))))
