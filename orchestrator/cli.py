"""The ``exo`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from orchestrator.common.paths import BUILD_DIR


def _build_fmus(args: argparse.Namespace) -> int:
    from codegen.build import build_fmus

    built = build_fmus(args.models or None, out=Path(args.out), force=args.force)
    for p in built:
        print(p)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from orchestrator.interop import verification as experiments

    out = Path(args.out)
    print(f"exo demo: running the section 3.2.3 experiments into {out}")
    rc = 0
    try:
        metrics = experiments.run_all(out, fmi_version=args.fmi_version)
    except (ValueError, RuntimeError, IndexError, TypeError) as exc:
        if args.no_scenarios:
            raise
        print(f"exo demo: the section 3.2.3 experiments failed: {exc}", file=sys.stderr)
        metrics, rc = {}, 1
    for key in sorted(metrics):
        print(f"  {key:50s} {metrics[key]: .6g}")
    print(f"exo demo: results (Parquet, CSV, metrics.json) and plots (PNG) are in {out.resolve()}")
    print(f"exo demo: figure {(out / 'section_3_2_3.png').resolve()}")
    if args.no_scenarios:
        return rc
    from orchestrator.scenarios.definition import scenario_files
    from orchestrator.scenarios.report import write_report
    from orchestrator.scenarios.run import run_many

    print("exo demo: running the scenario suite (orchestrator/scenarios/library)")
    docs = run_many(list(scenario_files()), out / "scenarios")
    for name, doc in docs.items():
        status = "ERROR" if "error" in doc else ", ".join(
            f"{r['key']} {'-' if r['ours'] is None else format(r['ours'], '.4g')}"
            + ("" if r["pass"] is None else (" pass" if r["pass"] else " FAIL"))
            for r in doc["comparison"]["rows"])
        print(f"  {name:36s} {status}")
    report = write_report(out / "scenarios", out,
                          extra=[("Model verification, thesis section 3.2.3 (Fig. 3.8)",
                                  out / "section_3_2_3.png")])
    print(f"exo demo: scenario results in {(out / 'scenarios').resolve()}")
    print(f"exo demo: report {report.resolve()}")
    return rc


def _scenario_list(args: argparse.Namespace) -> int:
    from orchestrator.scenarios.definition import load_scenario, scenario_files

    for name in scenario_files():
        sc = load_scenario(name)
        print(f"{name:36s} {'fast' if sc.fast else 'long':4s} {sc.stop:6g} s x{len(sc.runs)}  "
              f"{sc.source}")
    return 0


def _scenario_run(args: argparse.Namespace) -> int:
    from orchestrator.scenarios.definition import scenario_files
    from orchestrator.scenarios.run import run_many

    if args.all == bool(args.names):
        raise ValueError("exo scenario run: give scenario names or --all (not both)")
    names = list(scenario_files()) if args.all else args.names
    root = Path(args.out) if args.out else BUILD_DIR / "scenarios"
    # one scenario with --out: its results go into that directory itself (nothing else in it
    # is touched); several: one subdirectory per scenario
    docs = run_many(names, root, args.set, single_dir=len(names) == 1 and bool(args.out))
    failed = 0
    for name, doc in docs.items():
        if "error" in doc:
            failed += 1
            print(f"{name}: ERROR {doc['error'].splitlines()[0]}")
            continue
        parts = []
        for r in doc["comparison"]["rows"]:
            verdict = "" if r["pass"] is None else (" pass" if r["pass"] else " FAIL")
            seed = "" if r["seed"] is None else f" (seed {r['seed']:g})"
            if r.get("seed_verdict") in ("AGREES", "DISAGREES", "UNDETERMINED"):
                seed += f" {r['seed_verdict'].lower()}"
            ours = "nan" if r["ours"] is None else f"{r['ours']:.4g}"
            parts.append(f"{r['key']}={ours}{seed}{verdict}")
        print(f"{name}: " + "; ".join(parts))
    print(f"exo scenario: results in {root.resolve()}")
    return 1 if failed else 0


def _report(args: argparse.Namespace) -> int:
    from orchestrator.scenarios.report import write_report

    results = Path(args.results)
    path = write_report(results, Path(args.out) if args.out else None)
    print(f"exo report: {path.resolve()}")
    return 0


def _build_native(args: argparse.Namespace) -> int:
    from orchestrator.cosim.master import build_native

    print(build_native(force=args.force))
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from orchestrator.cosim.master import MasterError, run_system

    out = Path(args.out) if args.out else BUILD_DIR / "simulate" / Path(args.system).stem
    try:
        result, metrics = run_system(args.system, out, args.set)
    except MasterError as exc:
        print(f"exo simulate: {Path(args.system).name}: the run failed: {exc}", file=sys.stderr)
        if exc.written is not None:
            rows = 0 if exc.result is None else len(exc.result.time)
            print(f"exo simulate: the {rows} rows before the failure are in {out.resolve()} "
                  f"(metrics: {exc.written.name}, status failed)", file=sys.stderr)
        return 1
    span = result.time[-1] - result.time[0] if len(result.time) else 0.0
    print(f"exo simulate: {Path(args.system).name}: {span:g} s "
          f"simulated in {result.wall_time:.3g} s ({result.real_time_factor:.0f}x real time)")
    if result.stop_reason:
        print(f"exo simulate: the run ended at t = {result.end_time:.9g} ({result.status}): "
              f"{result.stop_reason}")
    print(f"exo simulate: results in {out.resolve()} (metrics: {metrics.name})")
    return 0


def _telemetry_record(args: argparse.Namespace) -> int:
    from orchestrator.hardware import telemetry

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
    from orchestrator.hardware import pil

    out = Path(args.out)
    if args.trace:
        trace = pil.trace_from_results(Path(args.trace))
    elif args.generated:
        trace = pil.generated_trace(args.steps, seed=args.seed)
    else:  # record one: a short co-simulation of a scenario's plant + controller
        trace = pil.recorded_trace(out, args.scenario, args.steps)
    modes = None
    if args.modes:
        arm = pil.ArmTarget(Path(args.elf))
        modes = [pil.mode_number(arm, m) for m in args.modes]
    metrics = pil.run(Path(args.elf), trace, modes, out=out, cost_every=args.cost_every)
    for key in sorted(metrics):
        if key.startswith(("cpu_share_1khz_", "max_abs_diff_")):
            print(f"  {key:45s} {metrics[key]: .6g}")
    print(f"exo pil: metrics.json in {out.resolve()}")
    return 0


def _grid_list(args: argparse.Namespace) -> int:
    from orchestrator.analysis.grid import find_grid, grid_files

    for name, path in grid_files().items():
        g = find_grid(str(path))
        print(f"{name:36s} {g.scheme:14s} {g.size:7d} configurations  {g.source}")
    return 0


def _grid_run(args: argparse.Namespace) -> int:
    from orchestrator.analysis.grid import run_grid

    res = run_grid(args.name, Path(args.out) if args.out else None, progress=True)
    m = res["metrics"]
    print(f"exo grid: {m['configurations']} configurations in {m['wall_time_s']:.1f} s")
    for r in m["ranges"]:
        modes = ", ".join(f"{k} {r[k]}" for k in ("continuous", "zoh", "sampled") if k in r)
        print(f"  {r['name']:24s} ours: {modes}; thesis: {r.get('thesis')}")
    print(f"exo grid: table, plots and metrics.json in {Path(res['out']).resolve()}")
    return 0


def _ssp_export(args: argparse.Namespace) -> int:
    from orchestrator.interop.ssp import export_ssp

    res = export_ssp(args.system, out=args.out, overrides=args.set, run=args.run,
                     parameter_files=args.ssv)
    for ref, value in res.exact_signals:
        print(f"exo ssp: {ref}: constant signal exported as its start value {value!r}")
    for w in res.warnings:
        print(f"exo ssp: warning: {w}", file=sys.stderr)
    print(f"exo ssp: {len(res.system.fmus)} components, {len(res.system.connections)} "
          f"connections -> {res.path}")
    return 0


def _sweep_run(args: argparse.Namespace) -> int:
    from orchestrator.sweeps.sweep import run_sweep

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

    scen = sub.add_parser("scenario", help="the seeds' experiments (orchestrator/scenarios/library)")
    scen_sub = scen.add_subparsers(dest="what", required=True)
    scen_list = scen_sub.add_parser("list", help="list the scenarios")
    scen_list.set_defaults(func=_scenario_list)
    scen_run = scen_sub.add_parser("run", help="run scenarios: Parquet/CSV, metrics.json, PNG")
    scen_run.add_argument("names", nargs="*", help="scenario names (exo scenario list)")
    scen_run.add_argument("--all", action="store_true", help="run every scenario")
    scen_run.add_argument("--out", default=None, help="output directory (default "
                          "build/scenarios/<name>; with several scenarios, their parent)")
    scen_run.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                          help="override FMU.PARAMETER=VALUE or system.KEY=VALUE (repeatable)")
    scen_run.set_defaults(func=_scenario_run)
    rep = sub.add_parser("report", help="HTML report of the scenario results")
    rep.add_argument("--results", default=str(BUILD_DIR / "scenarios"),
                     help="directory of the scenario results")
    rep.add_argument("--out", default=None, help="output directory (default: --results)")
    rep.set_defaults(func=_report)

    demo = sub.add_parser("demo", help="run the default demo")
    demo.add_argument("--out", default=str(BUILD_DIR / "demo"), help="output directory")
    demo.add_argument("--fmi-version", choices=("2", "3"), default="2")
    demo.add_argument("--no-scenarios", action="store_true",
                      help="only the section 3.2.3 experiments (no scenario suite, no report)")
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
    pil_p.add_argument("--trace", help="simulation result (Parquet/CSV) with the raw sensor outputs "
                       "(default: record one from a co-simulation of --scenario)")
    pil_p.add_argument("--scenario", default="thesis.gslqr_robustness_m0",
                       help="scenario whose plant + controller system records the trace")
    pil_p.add_argument("--generated", action="store_true",
                       help="a generated trace (--steps, --seed) instead of a co-simulation")
    pil_p.add_argument("--steps", type=int, default=1000, help="samples of the recorded or generated trace")
    pil_p.add_argument("--seed", type=int, default=0)
    pil_p.add_argument("--modes", nargs="*", help="modes by preset name (gslqr_constant ... position; default: all)")
    pil_p.add_argument("--cost-every", type=int, default=10, help="count the cost of every n-th step")
    pil_p.add_argument("--out", default=str(BUILD_DIR / "pil"), help="output directory")
    pil_p.set_defaults(func=_pil)
    grid = sub.add_parser("grid", help="linear stability grids (orchestrator/analysis/grids)")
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
    ssp = sub.add_parser("ssp", help="SSP 1.0 (System Structure and Parameterization)")
    ssp_sub = ssp.add_subparsers(dest="what", required=True)
    ssp_exp = ssp_sub.add_parser("export", help="write a system or scenario as an .ssp "
                                 "archive (orchestrator/interop/ssp.py)")
    ssp_exp.add_argument("system", help="system file, scenario file or scenario name")
    ssp_exp.add_argument("--out", default=None, help="archive (default build/ssp/<system>.ssp)")
    ssp_exp.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                         help="override FMU.PARAMETER=VALUE or system.KEY=VALUE (repeatable)")
    ssp_exp.add_argument("--run", default=None, help="scenario run (default: the first)")
    ssp_exp.add_argument("--ssv", action="store_true", help="parameter sets as resources/"
                         "<fmu>.ssv files instead of inline in the .ssd")
    ssp_exp.set_defaults(func=_ssp_export)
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
