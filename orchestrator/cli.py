"""The ``exo`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestrator.paths import BUILD_DIR


def _build_fmus(args: argparse.Namespace) -> int:
    from codegen.build import build_fmus

    built = build_fmus(args.models or None, out=Path(args.out), force=args.force)
    for p in built:
        print(p)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from orchestrator import experiments

    out = Path(args.out)
    print(f"exo demo: running the section 3.2.3 experiments into {out}")
    metrics = experiments.run_all(out, fmi_version=args.fmi_version)
    for key in sorted(metrics):
        print(f"  {key:50s} {metrics[key]: .6g}")
    print(f"exo demo: results (Parquet, CSV, metrics.json) and plots (PNG) are in {out.resolve()}")
    print(f"exo demo: figure {(out / 'section_3_2_3.png').resolve()}")
    return 0


def _build_native(args: argparse.Namespace) -> int:
    from orchestrator.master import build_native

    print(build_native(force=args.force))
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from orchestrator.master import run_system

    out = Path(args.out) if args.out else BUILD_DIR / "simulate" / Path(args.system).stem
    result, metrics = run_system(args.system, out, args.set)
    print(f"exo simulate: {Path(args.system).name}: {result.time[-1] - result.time[0]:g} s "
          f"simulated in {result.wall_time:.3g} s ({result.real_time_factor:.0f}x real time)")
    print(f"exo simulate: results in {out.resolve()} (metrics: {metrics.name})")
    return 0


def _telemetry_record(args: argparse.Namespace) -> int:
    from orchestrator import telemetry

    commands = []
    for spec in args.command or []:
        name, *vals = spec.split(":")
        commands.append((name.upper(), tuple(float(v) for v in vals if v)))
    out = Path(args.out)
    metrics = telemetry.record(args.port, out, args.duration, baud=args.baud,
                               control_hz=args.rate, commands=commands)
    for key in sorted(metrics):
        print(f"  {key:30s} {metrics[key]: .6g}")
    print(f"exo telemetry: time series and metrics.json in {out.resolve()}")
    return 0


def _pil(args: argparse.Namespace) -> int:
    from orchestrator import pil

    if args.trace:
        trace = pil.trace_from_results(Path(args.trace))
    else:
        trace = pil.generated_trace(args.steps, seed=args.seed)
    modes = [pil.MODES.index(m) for m in args.modes] if args.modes else range(len(pil.MODES))
    out = Path(args.out)
    metrics = pil.run(Path(args.elf), trace, modes, out=out, cost_every=args.cost_every)
    for key in sorted(metrics):
        if key.startswith(("cpu_share_1khz_", "max_abs_diff_")):
            print(f"  {key:45s} {metrics[key]: .6g}")
    print(f"exo pil: metrics.json in {out.resolve()}")
    return 0


def _grid_list(args: argparse.Namespace) -> int:
    from orchestrator.stability_grid import find_grid, grid_files

    for name, path in grid_files().items():
        g = find_grid(str(path))
        print(f"{name:36s} {g.scheme:14s} {g.size:7d} configurations  {g.source}")
    return 0


def _grid_run(args: argparse.Namespace) -> int:
    from orchestrator.stability_grid import run_grid

    res = run_grid(args.name, Path(args.out) if args.out else None, progress=True)
    m = res["metrics"]
    print(f"exo grid: {m['configurations']} configurations in {m['wall_time_s']:.1f} s")
    for r in m["ranges"]:
        modes = ", ".join(f"{k} {r[k]}" for k in ("continuous", "sampled") if k in r)
        print(f"  {r['name']:24s} ours: {modes}; thesis: {r.get('thesis')}")
    print(f"exo grid: table, plots and metrics.json in {Path(res['out']).resolve()}")
    return 0


def _sweep_run(args: argparse.Namespace) -> int:
    from orchestrator.sweep import run_sweep

    summary = run_sweep(args.spec, Path(args.out) if args.out else None, workers=args.workers,
                        scheduler=args.scheduler, retry_failed=args.retry_failed)
    print(f"exo sweep: {summary['runs']} runs ({summary['ran']} run now, {summary['skipped']} "
          f"already done, {summary['failed']} failed); results in {summary['table']}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    build = sub.add_parser("build", help="build artefacts")
    build_sub = build.add_subparsers(dest="what", required=True)
    fmus = build_sub.add_parser("fmus", help="generate, compile and zip the model FMUs")
    fmus.add_argument("models", nargs="*", help="model names (default: all)")
    fmus.add_argument("--out", default=str(BUILD_DIR), help="build directory")
    fmus.add_argument("--force", action="store_true", help="rebuild even if up to date")
    fmus.set_defaults(func=_build_fmus)
    native = build_sub.add_parser("native", help="compile the master's native loop "
                                  "(build/native/master.so)")
    native.add_argument("--force", action="store_true", help="rebuild even if up to date")
    native.set_defaults(func=_build_native)

    sim = sub.add_parser("simulate", help="co-simulate a system description (TOML)")
    sim.add_argument("system", help="system file (e.g. examples/systems/plant_arm.toml)")
    sim.add_argument("--out", default=None, help="output directory "
                     "(default build/simulate/<system>)")
    sim.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                     help="override FMU.PARAMETER=VALUE or system.KEY=VALUE (repeatable)")
    sim.set_defaults(func=_simulate)

    demo = sub.add_parser("demo", help="run the default demo")
    demo.add_argument("--out", default=str(BUILD_DIR / "demo"), help="output directory")
    demo.add_argument("--fmi-version", choices=("2", "3"), default="2")
    demo.set_defaults(func=_demo)

    tel = sub.add_parser("telemetry", help="DUE telemetry (firmware/due/due_protocol.h)")
    tel_sub = tel.add_subparsers(dest="what", required=True)
    rec = tel_sub.add_parser("record", help="record a run from the board into result files")
    rec.add_argument("--port", required=True, help="serial port of the telemetry link")
    rec.add_argument("--out", default=str(BUILD_DIR / "telemetry"), help="output directory")
    rec.add_argument("--duration", type=float, default=10.0, help="seconds to record")
    rec.add_argument("--baud", type=int, default=921600)
    rec.add_argument("--rate", type=float, default=None,
                     help="control rate in Hz (default: from the board's boot frame, else 1000)")
    rec.add_argument("--command", action="append",
                     help="command sent first, NAME[:ARG:...], e.g. set_mode:0, arm (repeatable)")
    rec.set_defaults(func=_telemetry_record)

    pil_p = sub.add_parser("pil", help="processor in the loop: firmware ELF in an emulated Cortex-M3")
    pil_p.add_argument("--elf", default=str(BUILD_DIR / "firmware" / "exo_due.elf"))
    pil_p.add_argument("--trace", help="simulation result (Parquet/CSV) with the raw sensor outputs")
    pil_p.add_argument("--steps", type=int, default=1000, help="steps of the generated trace")
    pil_p.add_argument("--seed", type=int, default=0)
    pil_p.add_argument("--modes", nargs="*", help="controller modes (default: all)")
    pil_p.add_argument("--cost-every", type=int, default=10, help="count the cost of every n-th step")
    pil_p.add_argument("--out", default=str(BUILD_DIR / "pil"), help="output directory")
    pil_p.set_defaults(func=_pil)
    grid = sub.add_parser("grid", help="linear stability grids (orchestrator/grids)")
    grid_sub = grid.add_subparsers(dest="what", required=True)
    grid_list = grid_sub.add_parser("list", help="list the named grids")
    grid_list.set_defaults(func=_grid_list)
    grid_run = grid_sub.add_parser("run", help="evaluate a grid: Parquet table, PNG maps, "
                                   "metrics.json")
    grid_run.add_argument("name", help="grid name (exo grid list) or a grid TOML file")
    grid_run.add_argument("--out", default=None, help="output directory "
                          "(default build/grids/<name>)")
    grid_run.set_defaults(func=_grid_run)

    sweep = sub.add_parser("sweep", help="batch parameter sweeps")
    sweep_sub = sweep.add_subparsers(dest="what", required=True)
    sweep_run = sweep_sub.add_parser("run", help="run (or resume) a sweep file")
    sweep_run.add_argument("spec", help="sweep TOML (e.g. examples/sweeps/vsm_variants.toml)")
    sweep_run.add_argument("--out", default=None, help="output directory "
                           "(default build/sweeps/<name>)")
    sweep_run.add_argument("--workers", type=int, default=None,
                           help="local worker processes (default: CPU count)")
    sweep_run.add_argument("--scheduler", default=None,
                           help="Dask distributed scheduler address (tcp://host:8786)")
    sweep_run.add_argument("--retry-failed", action="store_true",
                           help="run again the runs recorded as failed")
    sweep_run.set_defaults(func=_sweep_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"exo: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
