"""Benchmark: stability-grid engine vs a per-point python-control loop, and sweep throughput.

    .venv/bin/python bench/bench_stability.py [--configs 2000] [--no-sweep]

1. Classification speed: the same random configurations (boxes of thesis Eqs. 5.5/5.6) are
   classified (a) by orchestrator.analysis.stability.Engine (stacked matrices, batched eigenvalues) and
   (b) point by point with python-control: ``control.ss(A, B, C, D)`` and ``.poles()`` on the
   engine's closed-loop matrices (continuous) / ``ss(..., dt=ts)`` (zoh, sampled).  The
   verdicts must agree; the ratio of configurations per second is printed (reported numbers,
   never an assertion).
2. The complete k_L search (every crossing in [1, 39], stability.stability_intervals) per
   mode, in configurations per second, beside the search before issue 12 (16-point scan + one
   bisection, which misses narrow windows) and a python-control loop doing a dense scan
   (0.1 N m/rad, 381 points) of one configuration at a time.
3. Sweep throughput: the shipped design-variant sweep examples/sweeps/vsm_variants_plant.toml
   (plant + arm co-simulations through the master) with 1 and 2 local workers.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from orchestrator.analysis import stability as st
from orchestrator.common.paths import REPO_ROOT
from orchestrator.sweeps.sweep import run_sweep


def configs(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"m_h": 10 ** rng.uniform(-3, -1, n), "b_h": rng.uniform(0.1, 7.5, n),
            "k_h": rng.uniform(0.1, 75, n), "M_a": 10 ** rng.uniform(-3, -1, n),
            "B_a": rng.uniform(0.1, 5, n), "G_a": rng.uniform(0, 10, n),
            "M": rng.choice([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], n), "k_L": rng.uniform(1, 39, n)}


def bench_grid(n: int) -> None:
    eng = st.Engine("exo_payload")
    cfg = configs(n)
    eng.margins({k: v[:2] for k, v in cfg.items()}, zoh=True)  # FMU linearisations, loads
    t0 = time.perf_counter()
    m = eng.margins(cfg, zoh=True)
    t_engine = time.perf_counter() - t0
    p = st._arrays(cfg)
    with threadpool_limits(limits=1):
        Ac = eng.continuous(p)
        Az = eng.zoh(p)
        Ad = eng.sampled(p)
    ts = eng.c.ts
    t0 = time.perf_counter()
    agree = 0
    for i in range(n):
        nc, nz, nd = Ac.shape[1], Az.shape[1], Ad.shape[1]
        pc = control.ss(Ac[i], np.zeros((nc, 1)), np.zeros((1, nc)), 0).poles()
        pz = control.ss(Az[i], np.zeros((nz, 1)), np.zeros((1, nz)), 0, dt=ts).poles()
        pd = control.ss(Ad[i], np.zeros((nd, 1)), np.zeros((1, nd)), 0, dt=ts).poles()
        agree += ((pc.real.max() < 0) == (m["max_real"][i] < 0)) and \
                 ((np.abs(pz).max() < 1) == (m["max_abs_z_zoh"][i] < 1)) and \
                 ((np.abs(pd).max() < 1) == (m["max_abs_z"][i] < 1))
    t_loop = time.perf_counter() - t0
    print(f"stability, {n} configurations (continuous 6x6 + zoh 6x6 + sampled "
          f"{Ad.shape[1]}x{Ad.shape[1]}), one k_L each:")
    print(f"  engine (batched, incl. matrix build and ZOH): {n / t_engine:10.0f} configurations/s")
    print(f"  python-control ss + poles per point (matrices given): {n / t_loop:10.0f} configurations/s")
    print(f"  ratio engine / per-point loop: {t_loop / t_engine:.1f}x; verdicts agree: {agree}/{n}")


def bench_search(n: int, n_loop: int = 10) -> None:
    """The complete k_L search per mode vs the old scan and a python-control dense scan."""
    eng = st.Engine("exo_payload")
    cfg = configs(n, seed=1)
    cfg.pop("k_L")
    print(f"k_L search over [1, 39], {n} configurations (exo_payload):")
    for mode in st.MODES:
        t0 = time.perf_counter()
        res = eng.critical_stiffness(cfg, mode, 1.0, 39.0)
        t_new = time.perf_counter() - t0
        t0 = time.perf_counter()
        old = eng.critical_stiffness_scan(cfg, mode, 1.0, 39.0, 16, 0.01)
        t_old = time.perf_counter() - t0
        missed = int(np.sum(old["k_crit"] > res["k_crit"] + 0.02))
        print(f"  {mode:10s} every crossing: {n / t_new:8.0f} configurations/s "
              f"({int(np.sum(res['changes'] > 1))} non-monotonic); old scan + bisection: "
              f"{n / t_old:8.0f} configurations/s, its k_crit too high on {missed}")
    ks = np.linspace(1.0, 39.0, 381)
    t0 = time.perf_counter()
    for i in range(n_loop):
        p = st._arrays({**{k: v[i] for k, v in cfg.items()}, "k_L": ks})
        with threadpool_limits(limits=1):
            A = eng.continuous(p)
        for a in A:
            control.ss(a, np.zeros((6, 1)), np.zeros((1, 6)), 0).poles()
    t_pc = time.perf_counter() - t0
    print(f"  python-control dense scan (381 k_L, continuous, one configuration at a time): "
          f"{n_loop / t_pc:8.1f} configurations/s")


def bench_sweep() -> None:
    spec = REPO_ROOT / "examples" / "sweeps" / "vsm_variants_plant.toml"
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="exo-bench-sweep-"))
        try:
            res = run_sweep(spec, out, workers=workers, progress=False)
            print(f"sweep {spec.name}: {res['runs']} runs, {workers} worker(s): "
                  f"{res['wall_time_s']:.2f} s, {res['runs_per_second']:.2f} runs/s "
                  f"(incl. worker start-up)")
        finally:
            shutil.rmtree(out, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--configs", type=int, default=2000)
    ap.add_argument("--no-sweep", action="store_true", help="skip the sweep throughput part")
    args = ap.parse_args()
    bench_grid(args.configs)
    bench_search(min(args.configs, 1500))
    if not args.no_sweep:
        bench_sweep()
    return 0


if __name__ == "__main__":
    sys.exit(main())
