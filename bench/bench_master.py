"""Real-time factor of the co-simulation master on the plant + arm system.

The same system (ExoskeletonPlant + HumanArm through the cuff, a 2 Hz voluntary torque,
examples/systems/plant_arm.toml) is run

1. by the native master (joint CVODE integration of both ME FMUs, 1 ms output), and
2. by a plain Python loop over FMPy's FMI 2.0 Co-Simulation calls at 1 ms steps (the FMUs'
   embedded integrators), the "Python master" the issue compares against.

Then the scenario thesis.admittance_constant (plant ME + arm ME + GsLqrConstant CS at 1 ms,
orchestrator/scenarios/library): its real-time factor in the native master (issue target >= 200x) with
CVODE and the speed options (orchestrator.cosim.master.OPTIONS) all on and all off (the plain path:
two event iterations and CVODE restarts per sample, CVODE's own Jacobian at each), and with
the two Rosenbrock-W solvers (ROS34PW2 and the ode23s pair, the "auto" choice), side by side
in the same run, with the solver counters per controller sample, and the
same three FMUs all as Co-Simulation FMUs (1 ms communication step, voluntary torque held at its
bias 2 N m because libcosim has no signal sources) run by this master and by libcosim
(libcosimpy) in the same process, as a ratio.

Prints wall times, real-time factors and their ratios. Reported numbers, not assertions.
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

from orchestrator.cosim.master import ALL_OPTIONS, simulate
from orchestrator.cosim.system import load_system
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
    admittance(args.stop)


def admittance(stop: float) -> None:
    import copy

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    from orchestrator.cosim.system import apply_overrides, build_system
    from orchestrator.scenarios.definition import load_scenario

    sc = load_scenario("thesis.admittance_constant")
    raw = apply_overrides(sc.system_raw, [f"system.stop={stop}"])
    me = build_system(raw)
    print(f"thesis.admittance_constant, {stop:g} s (plant + arm ME joint CVODE, controller CS 1 ms)")
    best = {}
    runs_of = (("CVODE, plain path (options=0)", 0, "cvode"),
               ("CVODE, speed options on", ALL_OPTIONS, "cvode"),
               ("ROS34PW2, options on", ALL_OPTIONS, "ros34pw2"),
               (f"ode23s pair, options on (auto: {me.integrator})", ALL_OPTIONS, "ros23"))
    for label, opts, solver in runs_of:
        simulate(me, options=opts, solver=solver)
        runs = []
        for _ in range(3):            # the native run, and the whole call with its set-up
            c0 = time.perf_counter()
            r = simulate(me, options=opts, solver=solver)
            runs.append((r, time.perf_counter() - c0))
        r, call = min(runs, key=lambda rc: rc[0].wall_time)
        best[(opts, solver)] = r
        st, n = r.stats, r.stats["cs_steps"]
        print(f"  {label:44s} {r.wall_time * 1e3:8.2f} ms  {r.real_time_factor:6.0f}x real time "
              f"(issue target >= 200x; whole simulate() call incl. unpacking and loading "
              f"{call * 1e3:.0f} ms, {stop / call:.0f}x)")
        print("      per sample: " + ", ".join(
            f"{k} {st[key] / n:.2f}" for k, key in (
                ("steps", "steps"), ("RHS", "rhs_evaluations"), ("roots", "root_evaluations"),
                ("Jacobians", "jacobian_evaluations"), ("reused", "jacobian_reuses"),
                ("restarts", "solver_restarts"), ("event iterations", "event_iterations"),
                ("error-test failures", "error_test_failures"),
                ("skipped event iterations", "skipped_event_iterations"))))
    plain = best[(0, "cvode")]
    for (opts, solver), r in best.items():
        if (opts, solver) == (0, "cvode"):
            continue
        print(f"  {solver} options {opts}: speed-up over the plain CVODE path "
              f"{plain.wall_time / r.wall_time:.2f}x; largest difference of the recorded "
              "variables: " + ", ".join(f"{k} {float(abs(plain[k] - r[k]).max()):.1e}"
                                        for k in ("plant.theta_p", "arm.tau_act")))
    # all-CS variant: the same FMUs, every one stepped at 1 ms
    cs_raw = copy.deepcopy(raw)
    for f in cs_raw["fmus"].values():
        f["kind"], f["period"] = "CS", 1e-3
    cs_raw["signals"] = [{"to": "arm.tau_h", "type": "constant", "value": 2.0}]
    cs = build_system(cs_raw)
    simulate(cs)
    r_cs = min((simulate(cs) for _ in range(3)), key=lambda r: r.wall_time)
    n = round(stop / 1e-3)
    log_output_level(CosimLogLevel.ERROR)     # its default trace logging would dominate
    ex = CosimExecution.from_step_size(step_size=int(1e-3 * 1e9))
    idx = {}
    for name, inst in cs.fmus.items():
        idx[name] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(inst.path), instance_name=name))
        for pname, value in inst.parameters.items():
            v = inst.variables[pname]
            if v.type == "Real":
                ex.real_initial_value(idx[name], v.vr, float(value))
            elif v.type == "Integer":
                ex.integer_initial_value(idx[name], v.vr, int(value))
            else:
                ex.boolean_initial_value(idx[name], v.vr, bool(value))
    tau_h = cs.fmus["arm"].variables["tau_h"].vr
    ex.real_initial_value(idx["arm"], tau_h, 2.0)
    for src, dst in cs.connections:
        v = cs.fmus[src.fmu].variables[src.var]
        w = cs.fmus[dst.fmu].variables[dst.var]
        connect = {"Real": ex.connect_real_variables, "Integer": ex.connect_integer_variables,
                   "Boolean": ex.connect_boolean_variables}[v.type]
        connect(idx[src.fmu], v.vr, idx[dst.fmu], w.vr)
    t0 = time.perf_counter()
    ok = ex.step(n)
    wall_lc = time.perf_counter() - t0
    print(f"same FMUs all Co-Simulation, 1 ms steps ({'ok' if ok else 'libcosim step FAILED'})")
    print(f"  native master: {r_cs.wall_time * 1e3:8.2f} ms  {r_cs.real_time_factor:8.0f}x real time")
    print(f"  libcosim:      {wall_lc * 1e3:8.2f} ms  {stop / wall_lc:8.0f}x real time")
    print(f"  ratio libcosim / native master: {wall_lc / r_cs.wall_time:.2f}")


if __name__ == "__main__":
    main()
