"""Benchmark: FMU call costs against the plain-C floor, printed as ratios (never asserted).

Measures, in one run and one after the other on the same machine:

* the floor: the plant's own equation function ``model_evaluate`` called in a C loop;
* ``fmi2GetDerivatives`` (with ``fmi2SetTime`` and ``fmi2SetContinuousStates``) of the
  built FMU, called from C through its exported FMI 2.0 API;
* the same call made from Python through FMPy's ctypes bindings;
* one 10 s Co-Simulation run (1 ms communication steps, embedded Dormand-Prince 5(4)) from
  C, and through ``fmpy.simulate_fmu``.

usage: python bench/bench_fmu.py [--calls N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy

from codegen.build import build_fmus
from orchestrator.common.paths import BUILD_DIR, REPO_ROOT, fmu_path

MODEL = "ExoskeletonPlant"


def compile_harness(workdir: Path) -> Path:
    """The C harness, linked with the plant's model code (the floor) and dlopen-ing the FMU."""
    import tomllib

    manifest_dir = REPO_ROOT / "fmus" / "models" / MODEL
    manifest = tomllib.loads((manifest_dir / "manifest.toml").read_text())
    sources = [str((manifest_dir / s).resolve()) for s in manifest["model"]["sources"]]
    exe = workdir / "bench_fmu"
    cmd = ["cc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
           "-I", str(REPO_ROOT / "fmus" / "runtime"), "-I", str(BUILD_DIR / "gen" / MODEL),
           "-I", str(REPO_ROOT / "fmus" / "physics"),
           "-I", os.path.join(os.path.dirname(fmpy.__file__), "c-code"),
           str(REPO_ROOT / "bench" / "bench_fmu.c"), str(BUILD_DIR / "gen" / MODEL / "model_vars.c"),
           *sources, "-ldl", "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True)
    return exe


def python_derivative_cost(fmu: Path, n: int) -> float:
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Model

    md = read_model_description(str(fmu))
    unzip = fmpy.extract(str(fmu))
    m = FMU2Model(guid=md.guid, unzipDirectory=unzip,
                  modelIdentifier=md.modelExchange.modelIdentifier, instanceName="py")
    m.instantiate()
    m.setupExperiment(startTime=0.0)
    m.enterInitializationMode()
    m.exitInitializationMode()
    m.newDiscreteStates()
    m.enterContinuousTimeMode()
    nx = md.numberOfContinuousStates
    import ctypes
    x = (ctypes.c_double * nx)()
    dx = (ctypes.c_double * nx)()
    t0 = time.perf_counter()
    for k in range(n):
        x[0] = 1e-3 * (k & 1023)
        m.setTime(1e-6 * k)
        m.setContinuousStates(x, nx)
        m.getDerivatives(dx, nx)
    cost = (time.perf_counter() - t0) / n
    m.terminate()
    m.freeInstance()
    return cost


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200_000)
    args = ap.parse_args()
    build_fmus([MODEL])
    fmu = fmu_path(MODEL, "2")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        exe = compile_harness(work)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(work / "fmu")
        so = work / "fmu" / "binaries" / "linux64" / f"{MODEL}.so"
        out = subprocess.run([str(exe), str(so), str(args.calls)], check=True,
                             capture_output=True, text=True).stdout
    c = {k: float(v) for k, v in (line.split() for line in out.splitlines())}
    py_call = python_derivative_cost(fmu, max(args.calls // 10, 1000))
    t0 = time.perf_counter()
    fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=10.0, step_size=1e-3,
                      output_interval=1e-3)
    fmpy_cs = time.perf_counter() - t0
    floor = c["floor_model_evaluate_ns"]
    print(f"{MODEL}: {args.calls} calls, measured in one run")
    print(f"  floor: model_evaluate in a C loop          {floor:10.1f} ns/call   1.00x")
    print(f"  fmi2GetDerivatives from C (+SetTime/States) {c['fmi2GetDerivatives_ns']:10.1f} "
          f"ns/call {c['fmi2GetDerivatives_ns'] / floor:6.2f}x")
    print(f"  fmi2GetDerivatives from Python (FMPy ctypes) {1e9 * py_call:9.1f} ns/call "
          f"{1e9 * py_call / floor:6.1f}x")
    print(f"  10 s CS run (1 ms steps) from C             {c['cs_10s_run_ms']:10.2f} ms "
          f"= {c['cs_10s_run_in_floor_calls']:.0f} floor calls, "
          f"{10.0 / (1e-3 * c['cs_10s_run_ms']):.0f}x real time")
    print(f"  10 s CS run via fmpy.simulate_fmu           {1e3 * fmpy_cs:10.2f} ms "
          f"({fmpy_cs / (1e-3 * c['cs_10s_run_ms']):.1f}x the C loop)")


if __name__ == "__main__":
    main()
