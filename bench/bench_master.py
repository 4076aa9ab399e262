"""Real-time factor of the co-simulation master on the plant + arm system.

The same system (ExoskeletonPlant + HumanArm through the cuff, a 2 Hz voluntary torque,
examples/systems/plant_arm.toml) is run

1. by the native master (joint CVODE integration of both ME FMUs, 1 ms output), and
2. by a plain Python loop over FMPy's FMI 2.0 Co-Simulation calls at 1 ms steps (the FMUs'
   embedded integrators), the "Python master" the issue compares against.

Prints wall times, real-time factors and their ratio. A reported number, not an assertion.
Run: .venv/bin/python bench/bench_master.py [--stop 10]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from orchestrator.master import simulate
from orchestrator.system import load_system
from tests.fmi_helpers import instance


def python_loop(stop: float, h: float, plant_params: dict, arm_params: dict) -> float:
    n = round(stop / h)
    t0 = time.perf_counter()
    with instance("ExoskeletonPlant", "2", "CS", params=plant_params) as plant, \
            instance("HumanArm", "2", "CS", params=arm_params) as arm:
        vr_p = [plant.vr("theta_p"), plant.vr("omega_p")]
        vr_a_in = [arm.vr("theta_p"), arm.vr("omega_p"), arm.vr("tau_h")]
        vr_tau = [arm.vr("tau_act")]
        vr_tau_in = [plant.vr("tau_act")]
        for k in range(n):
            t = k * h
            th, om = plant.fmu.getReal(vr_p)
            arm.fmu.setReal(vr_a_in, [th, om, 0.5 * math.sin(2 * math.pi * t)])
            plant.fmu.setReal(vr_tau_in, arm.fmu.getReal(vr_tau))
            plant.fmu.doStep(t, h)
            arm.fmu.doStep(t, h)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stop", type=float, default=10.0)
    args = ap.parse_args()
    system = load_system(ROOT / "examples" / "systems" / "plant_arm.toml",
                         [f"system.stop={args.stop}"])
    simulate(system)                                  # warm-up (build, page cache)
    res = min((simulate(system) for _ in range(3)), key=lambda r: r.wall_time)
    plant = system.fmus["plant"].parameters
    arm = system.fmus["arm"].parameters
    wall_py = python_loop(args.stop, 1e-3, plant, arm)
    print(f"plant+arm, {args.stop:g} s simulated, 1 ms output/coupling")
    print(f"  native master (ME, CVODE): {res.wall_time * 1e3:8.2f} ms  "
          f"{res.real_time_factor:8.0f}x real time  ({int(res.stats['steps'])} steps, "
          f"{int(res.stats['rhs_evaluations'])} RHS)")
    print(f"  Python loop over FMPy (CS): {wall_py * 1e3:8.2f} ms  "
          f"{args.stop / wall_py:8.0f}x real time")
    print(f"  ratio Python loop / native master: {wall_py / res.wall_time:.1f}")


if __name__ == "__main__":
    main()
