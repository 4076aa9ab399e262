"""The ``exo`` command line.

Every command reports a failure as ``exo <command>: <message>`` on stderr, never as a Python
traceback (``exo --traceback <command> ...`` shows it), and exits 2 for a usage error, 1 for
any other failure (orchestrator/common/errors.py).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from orchestrator import __version__
from orchestrator.common.errors import ExoError, UsageError, explain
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
        raise UsageError("give scenario names or --all (not both); `exo scenario list` "
                         "lists the names")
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
    if args.strict and _strict_failures("scenario run", docs.items()):
        return 1
    return 1 if failed else 0


def _strict_failures(command: str, docs: Iterable[tuple[str, dict[str, Any] | None]]) -> int:
    """``--strict``: print every requirement that failed (a metric's verdict FAIL) and every
    scenario that did not run on stderr; their number (0: all met)."""
    from orchestrator.scenarios.report import requirement_failures

    lines = []
    for name, doc in docs:
        if doc is None or "error" in doc:
            lines.append(f"{name}: did not run, its requirements are not verified")
        else:
            lines += requirement_failures(name, doc)
    for line in lines:
        print(f"exo {command}: --strict: {line}", file=sys.stderr)
    if lines:
        print(f"exo {command}: --strict: {len(lines)} failure{'' if len(lines) == 1 else 's'}, "
              "exit 1", file=sys.stderr)
    return len(lines)


def _report(args: argparse.Namespace) -> int:
    from orchestrator.scenarios.report import collect, write_report

    results = Path(args.results)
    path = write_report(results, Path(args.out) if args.out else None)
    print(f"exo report: {path.resolve()}")
    if args.strict and _strict_failures(
            "report", [(name, doc) for name, _, doc, _ in collect(results)]):
        return 1
    return 0


def _build_native(args: argparse.Namespace) -> int:
    from orchestrator.cosim.master import build_native

    print(build_native(force=args.force))
    return 0


_FMU_ONLY = ("interface", "step_size", "start_value", "input_file", "output_variables",
             "log_fmi_calls")
"""``exo simulate`` options that apply to one FMU only (their dest names)."""
_BOTH = {"start_time": "start", "stop_time": "stop", "output_interval": "output_interval",
         "relative_tolerance": "rtol", "absolute_tolerance": "atol", "solver": "solver"}
"""``exo simulate`` options that apply to a system file too, as ``--set system.KEY``."""


def _simulate(args: argparse.Namespace) -> int:
    if Path(args.system).suffix.lower() == ".fmu":
        return _simulate_fmu(args)
    if Path(args.system).suffix.lower() in (".ssp", ".ssd"):
        return _simulate_ssp(args)
    from orchestrator.cosim.master import MasterError, run_system

    given = [f"--{d.replace('_', '-')}" for d in _FMU_ONLY if getattr(args, d)]
    if given:
        raise UsageError(f"{', '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to one FMU "
                         "(exo simulate MODEL.fmu); for a system file set values with --set "
                         "FMU.VARIABLE=VALUE")
    sets = [f'system.{key}="{getattr(args, d)}"' if d == "solver" else
            f"system.{key}={getattr(args, d)!r}"
            for d, key in _BOTH.items() if getattr(args, d) is not None]
    out = Path(args.out) if args.out else BUILD_DIR / "simulate" / Path(args.system).stem
    try:
        result, metrics = run_system(args.system, out, [*sets, *args.set])
    except MasterError as exc:
        return _report_failed_run(Path(args.system).name, exc, out)
    span = result.time[-1] - result.time[0] if len(result.time) else 0.0
    print(f"exo simulate: {Path(args.system).name}: {span:g} s "
          f"simulated in {result.wall_time:.3g} s ({result.real_time_factor:.0f}x real time)")
    if result.stop_reason:
        print(f"exo simulate: the run ended at t = {result.end_time:.9g} ({result.status}): "
              f"{result.stop_reason}")
    print(f"exo simulate: results in {out.resolve()} (metrics: {metrics.name})")
    return 0


def _report_failed_run(name: str, exc: Any, out: Path) -> int:
    """A run that failed: the error, where the rows before the failure were kept; exit 1."""
    print(f"exo simulate: {name}: the run failed: {exc}", file=sys.stderr)
    if exc.written is not None:
        rows = 0 if exc.result is None else len(exc.result.time)
        print(f"exo simulate: the {rows} rows before the failure are in {out.resolve()} "
              f"(metrics: {exc.written.name}, status failed)", file=sys.stderr)
    return 1


def _simulate_fmu(args: argparse.Namespace) -> int:
    from orchestrator.cosim import single_fmu

    opts = single_fmu.Options(
        interface=args.interface, start_time=args.start_time, stop_time=args.stop_time,
        output_interval=args.output_interval, step_size=args.step_size,
        start_values=[*args.start_value, *args.set],
        input_file=Path(args.input_file) if args.input_file else None,
        output_variables=args.output_variables,
        relative_tolerance=args.relative_tolerance, absolute_tolerance=args.absolute_tolerance,
        solver=args.solver,
        log_fmi_calls=Path(args.log_fmi_calls) if args.log_fmi_calls else None)
    fmu = Path(args.system)
    out = Path(args.out) if args.out else BUILD_DIR / "simulate" / fmu.stem
    from orchestrator.cosim.master import MasterError

    try:
        run = single_fmu.run(fmu, out, opts)
    except MasterError as exc:
        return _report_failed_run(fmu.name, exc, out)
    for note in run.description.notes:
        print(f"exo simulate: note: {note}", file=sys.stderr)
    res, system = run.result, run.system
    kind = "Co-Simulation" if run.description.interface == "cs" else "Model Exchange"
    inst = system.fmus[run.description.instance]
    print(f"exo simulate: {fmu.name} (FMI {inst.fmi_version}.0, {kind}"
          + (f", step {inst.period:g} s" if inst.period else f", {system.integrator}")
          + f"): {system.start:g} .. {system.stop:g} s, {len(res.time)} rows of "
          f"{len(res.values)} variables, in {res.wall_time:.3g} s")
    if opts.log_fmi_calls is not None:
        print(f"exo simulate: FMI calls logged to {opts.log_fmi_calls.resolve()}")
    print(f"exo simulate: results in {out.resolve()} ({run.timeseries.name}, .csv, "
          f"{run.metrics.name})")
    return 0


def _simulate_ssp(args: argparse.Namespace) -> int:
    from orchestrator.interop import ssp_import

    given = [f"--{d.replace('_', '-')}" for d in _FMU_ONLY
             if d not in ("interface", "output_variables") and getattr(args, d)]
    if given:
        raise UsageError(f"{', '.join(given)} appl{'y' if len(given) > 1 else 'ies'} to one FMU "
                         "(exo simulate MODEL.fmu); for an SSP set values with --set "
                         "COMPONENT.VARIABLE=VALUE")
    sets = [f'system.{key}="{getattr(args, d)}"' if d == "solver" else
            f"system.{key}={getattr(args, d)!r}"
            for d, key in _BOTH.items() if getattr(args, d) is not None]
    ssp = Path(args.system)
    out = Path(args.out) if args.out else BUILD_DIR / "simulate" / ssp.stem
    opts = ssp_import.Options(interface=args.interface, overrides=[*sets, *args.set],
                              output_variables=args.output_variables)
    from orchestrator.cosim.master import MasterError

    try:
        run = ssp_import.run(ssp, out, opts)
    except MasterError as exc:
        return _report_failed_run(ssp.name, exc, out)
    for note in run.imported.notes:
        print(f"exo simulate: note: {note}", file=sys.stderr)
    res, system = run.result, run.system
    comps = ", ".join(f"{n} {f.kind}" + (f" {f.period:g} s" if f.period else "")
                      for n, f in system.fmus.items())
    print(f"exo simulate: {ssp.name} (SSP, {comps}): {system.start:g} .. {system.stop:g} s, "
          f"{len(res.time)} rows of {len(res.values)} variables, in {res.wall_time:.3g} s")
    print(f"exo simulate: results in {out.resolve()} ({run.timeseries.name}, .csv, "
          f"{run.metrics.name})")
    return 0


def _validate_ssp(path: Path, sets: list[str], interface: str | None) -> int:
    from orchestrator.interop import ssp_import

    res = ssp_import.validate(path, ssp_import.Options(interface=interface, overrides=sets))
    for note in res.imported.notes:
        print(f"{path}: note: {note}")
    for problem in res.schema:
        print(f"{path}: warning: not valid against the SSP 1.0 schema (FMPy's XSD): {problem}")
    system = res.system
    comps = ", ".join(f"{n} (FMI {f.fmi_version}.0 {f.kind}"
                      + (f", step {f.period:g} s)" if f.period else ")")
                      for n, f in system.fmus.items())
    n_values = sum(len(f.parameters) for f in system.fmus.values())
    def n(count: int, what: str) -> str:
        return f"{count} {what}{'' if count == 1 else 's'}"

    print(f"{path}: valid SSP system {system.name}: {n(len(system.fmus), 'component')} "
          f"({comps}), {n(len(system.connections), 'connection')}, "
          f"{n(n_values, 'parameter value')}, "
          f"{system.start:g} .. {system.stop:g} s; solver {system.integrator}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from orchestrator.cosim import fmu_info

    doc = fmu_info.info(args.fmu)
    if args.json:
        import json

        print(json.dumps(doc, indent=2, default=str))
    else:
        print(fmu_info.format_info(doc))
    return 0


class ValidationFailed(ExoError):
    """``exo validate`` found problems (the message lists them)."""


def _validate(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if path.suffix.lower() == ".fmu":
        from orchestrator.cosim import fmu_info

        res = fmu_info.validate(path)
        for note in res.notes:
            print(f"{path}: note: {note}")
        if not res.ok:
            n = len(res.problems)
            raise ValidationFailed(f"{path}: {n} problem{'s' if n > 1 else ''}:\n  "
                                   + "\n  ".join(res.problems))
        md = fmu_info.info(path)
        kinds = " and ".join(i["name"] for i in md["interfaces"]) or "no interface"
        print(f"{path}: valid (FMI {md['fmi_version']}, {kinds}; FMPy's validation and exo's "
              "checks)")
        return 0
    if path.suffix.lower() in (".ssp", ".ssd"):
        return _validate_ssp(path, args.set, args.interface)
    if args.interface:
        raise UsageError("--interface applies to an SSP (exo validate SYSTEM.ssp)")
    if path.suffix.lower() != ".toml":
        raise UsageError(f"{path}: give an FMU (.fmu), a system or a scenario file (.toml) "
                         "or an SSP (.ssp)")
    import tomllib

    try:
        is_scenario = "scenario" in tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        is_scenario = False      # load_system names the problem
    if is_scenario:
        from orchestrator.scenarios.definition import load_scenario

        sc = load_scenario(path, args.set)
        print(f"{path}: valid scenario {sc.name} ({len(sc.runs)} run"
              f"{'s' if len(sc.runs) > 1 else ''}, {len(sc.metrics)} metrics)")
        return 0
    from orchestrator.cosim.system import load_system

    system = load_system(path, args.set)
    print(f"{path}: valid system {system.name} ({len(system.fmus)} FMUs, "
          f"{len(system.connections)} connections, {len(system.signals)} signals, "
          f"{len(system.noise)} noise sources, {len(system.events)} events; solver "
          f"{system.integrator})")
    return 0


def _telemetry_record(args: argparse.Namespace) -> int:
    from orchestrator.hardware import telemetry

    commands = []
    for spec in args.command or []:
        name, *vals = spec.split(":")
        try:
            commands.append((name.upper(), tuple(float(v) for v in vals if v)))
        except ValueError:
            raise UsageError(f"--command {spec!r}: the arguments after NAME must be numbers "
                             "(NAME[:ARG:...], e.g. set_mode:0)") from None
    out = Path(args.out)
    metrics = telemetry.record(args.port, out, args.duration, baud=args.baud,
                               control_hz=args.rate, commands=commands)
    for key in sorted(metrics):
        print(f"  {key:30s} {metrics[key]: .6g}")
    bad = {k: int(metrics.get(f"frames_{k}", 0)) for k in ("bad_crc", "bad_length", "unknown_type")}
    print(f"exo telemetry: skipped {sum(bad.values())} malformed frame(s): {bad['bad_crc']} bad "
          f"CRC, {bad['bad_length']} bad length, {bad['unknown_type']} unknown type")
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
          f"already done; {summary['ok']} ok, {summary['failed']} failed, "
          f"{summary['crashed']} crashed); results in {summary['table']}")
    for p in summary["problems"]:
        params = ", ".join(f"{k}={v}" for k, v in p["params"].items())
        print(f"exo sweep: {p['status']}: run {p['key']} ({params}): {p['error']}",
              file=sys.stderr)
    return 1 if summary["problems"] else 0


def _version() -> str:
    import platform

    import fmpy

    return f"exo {__version__} (FMPy {fmpy.__version__}, Python {platform.python_version()})"


class _VersionAction(argparse.Action):
    """``--version``: print the versions and exit (FMPy imported only then)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(_version())
        parser.exit()


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    from orchestrator.cosim.system import SOLVERS

    sim = sub.add_parser(
        "simulate", help="co-simulate a system description (TOML or SSP) or run one FMU",
        description="Co-simulate a system file or an SSP 1.0 archive, or run one FMU alone "
        "with the options of fmusim and FMPy (defaults from the FMU's DefaultExperiment; "
        "interface: Co-Simulation when the FMU offers it, else Model Exchange, as fmusim "
        "chooses). An SSP runs its components, connections, parameter bindings and default "
        "experiment (orchestrator/interop/ssp_import.py). "
        "Examples: exo simulate examples/systems/plant_arm.toml --stop-time 2; "
        "exo simulate build/fmus/fmi2/HumanArm.fmu --interface me --start-value tau_h=0.5; "
        "exo simulate build/fmus/fmi3/ExoskeletonPlant.fmu --stop-time 1 "
        "--log-fmi-calls calls.log; "
        "exo ssp export examples/systems/plant_arm.toml --out plant_arm.ssp && "
        "exo simulate plant_arm.ssp")
    sim.add_argument("system", metavar="SYSTEM.toml|MODEL.fmu|SYSTEM.ssp",
                     help="system file (e.g. examples/systems/plant_arm.toml), an FMU "
                     "(e.g. build/fmus/fmi2/HumanArm.fmu) or an SSP 1.0 archive (.ssp, or "
                     "an unpacked one's .ssd)")
    sim.add_argument("--out", default=None, help="output directory "
                     "(default build/simulate/<system or FMU name>)")
    sim.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                     help="system file or SSP: override FMU.PARAMETER=VALUE or "
                     "system.KEY=VALUE; FMU: the same as --start-value NAME=VALUE (repeatable)")
    both = sim.add_argument_group("run settings (an FMU, or a system file as --set system.KEY)")
    both.add_argument("--start-time", type=float, default=None, metavar="T",
                      help="start time in s (default: DefaultExperiment startTime, else 0; "
                      "system: [system] start)")
    both.add_argument("--stop-time", type=float, default=None, metavar="T",
                      help="stop time in s (default: DefaultExperiment stopTime, else start + 1; "
                      "system: [system] stop)")
    both.add_argument("--output-interval", type=float, default=None, metavar="DT",
                      help="interval of the recorded rows in s (default: DefaultExperiment "
                      "stepSize, else (stop - start) / 500; system: [system] output_interval)")
    both.add_argument("--relative-tolerance", type=float, default=None, metavar="RTOL",
                      help="relative tolerance of the ME solver (default: DefaultExperiment "
                      "tolerance, else 1e-6)")
    both.add_argument("--absolute-tolerance", type=float, default=None, metavar="ATOL",
                      help="absolute tolerance, times each state's nominal (default 1e-8)")
    both.add_argument("--solver", choices=SOLVERS, default=None,
                      help="integrator of the Model Exchange states (default auto: cvode, or "
                      "ros23 when CS FMUs sample ME ones)")
    one = sim.add_argument_group("one FMU (MODEL.fmu)")
    one.add_argument("--interface", choices=("me", "cs"), default=None,
                     help="Model Exchange (integrated by the master) or Co-Simulation (the "
                     "FMU steps itself); default cs when the FMU offers it, else me. SSP: "
                     "for the components whose implementation is \"any\"")
    one.add_argument("--step-size", type=float, default=None, metavar="H",
                     help="CS: communication step in s (default: the output interval, or the "
                     "DefaultExperiment stepSize of a fixed-step FMU); ME: the solver's "
                     "largest step")
    one.add_argument("--start-value", action="append", default=[], metavar="NAME=VALUE",
                     help="start value of a parameter, input or variable with an exact start, "
                     "e.g. k=2 (TOML scalars: 2, 1e-3, true; repeatable)")
    one.add_argument("--input-file", default=None, metavar="CSV",
                     help="inputs over time: a CSV with a header, the first column the time, "
                     "the others named after inputs (continuous Real inputs interpolated "
                     "linearly, the others held)")
    one.add_argument("--output-variables", action="extend", nargs="+", default=None,
                     metavar="NAME", help="variables to record (names, or comma-separated; "
                     "default: the outputs). SSP: COMPONENT.VARIABLE names (default: the "
                     "exporter's list, else every output)")
    one.add_argument("--log-fmi-calls", default=None, metavar="FILE",
                     help="write every FMI call with its arguments and status to FILE")
    sim.set_defaults(func=_simulate)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="exo", description="The exoskeleton FMU/Modelica toolchain: build the FMUs, "
        "simulate a system or one FMU, inspect and validate FMUs, run the seeds' scenarios, "
        "stability grids and sweeps, export SSP, talk to the board.",
        epilog="A failure prints `exo COMMAND: message` and exits 1 (2 for a usage error); "
        "`exo --traceback COMMAND ...` shows the Python traceback.")
    parser.add_argument("--version", action=_VersionAction,
                        help="print the versions of exo, FMPy and Python and exit")
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, show the Python traceback (for bug reports)")
    sub = parser.add_subparsers(dest="exo_command", required=True, metavar="COMMAND")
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

    _add_simulate(sub)
    info = sub.add_parser("info", help="what an FMU is: FMI version, interfaces, platforms, "
                          "default experiment, variables")
    info.add_argument("fmu", metavar="MODEL.fmu",
                      help="the FMU (e.g. build/fmus/fmi2/ExoskeletonPlant.fmu)")
    info.add_argument("--json", action="store_true", help="print a JSON document instead")
    info.set_defaults(func=_info)
    val = sub.add_parser("validate", help="check an FMU (FMPy's validation and exo's checks), "
                         "a system or scenario file or an SSP; exit 1 with the problems")
    val.add_argument("file", metavar="MODEL.fmu|SYSTEM.toml|SYSTEM.ssp",
                     help="an FMU (e.g. build/fmus/fmi3/HumanArm.fmu), a system file (e.g. "
                     "examples/systems/plant_arm.toml), a scenario file or an SSP 1.0 "
                     "archive (XML, referenced files, names, types, units: the import of "
                     "exo simulate SYSTEM.ssp without the run)")
    val.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                     help="system or scenario file or SSP: check with FMU.PARAMETER=VALUE or "
                     "system.KEY=VALUE overrides (repeatable)")
    val.add_argument("--interface", choices=("me", "cs"), default=None,
                     help="SSP: check the components whose implementation is \"any\" as Model "
                     "Exchange or Co-Simulation (as exo simulate --interface)")
    val.set_defaults(func=_validate)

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
    scen_run.add_argument("--strict", action="store_true",
                          help="exit 1 when a requirement fails (a metric's verdict FAIL) or a "
                          "scenario does not run, naming each on stderr (for CI)")
    scen_run.set_defaults(func=_scenario_run)
    rep = sub.add_parser("report", help="HTML report of the scenario results")
    rep.add_argument("--results", default=str(BUILD_DIR / "scenarios"),
                     help="directory of the scenario results")
    rep.add_argument("--out", default=None, help="output directory (default: --results)")
    rep.add_argument("--strict", action="store_true",
                     help="exit 1 (after writing the report) when a requirement of the results "
                     "fails (a metric's verdict FAIL) or a scenario did not run, naming each "
                     "on stderr (for CI)")
    rep.set_defaults(func=_report)

    demo = sub.add_parser("demo", help="run the default demo")
    demo.add_argument("--out", default=str(BUILD_DIR / "demo"), help="output directory")
    demo.add_argument("--fmi-version", choices=("2", "3"), default="2",
                      help="FMI version of the FMUs the experiments run (default 2)")
    demo.add_argument("--no-scenarios", action="store_true",
                      help="only the section 3.2.3 experiments (no scenario suite, no report)")
    demo.set_defaults(func=_demo)

    tel = sub.add_parser("telemetry", help="DUE telemetry (firmware/due/due_protocol.h)")
    tel_sub = tel.add_subparsers(dest="what", required=True)
    rec = tel_sub.add_parser("record", help="record a run from the board into result files")
    rec.add_argument("--port", required=True, help="serial port of the telemetry link")
    rec.add_argument("--out", default=str(BUILD_DIR / "telemetry"), help="output directory")
    rec.add_argument("--duration", type=float, default=10.0, help="seconds to record")
    rec.add_argument("--baud", type=int, default=921600,
                     help="baud rate of the serial link (default 921600, the firmware's)")
    rec.add_argument("--rate", type=float, default=None,
                     help="control rate in Hz (default: from the board's boot frame, else 1000)")
    rec.add_argument("--command", action="append",
                     help="command sent first, NAME[:ARG:...], e.g. set_mode:0, arm (repeatable)")
    rec.set_defaults(func=_telemetry_record)

    pil_p = sub.add_parser("pil", help="processor in the loop: firmware ELF in an emulated Cortex-M3")
    pil_p.add_argument("--elf", default=str(BUILD_DIR / "firmware" / "exo_due.elf"),
                       help="firmware ELF (default build/firmware/exo_due.elf, `make firmware`)")
    pil_p.add_argument("--trace", help="simulation result (Parquet/CSV) with the raw sensor outputs "
                       "(default: record one from a co-simulation of --scenario)")
    pil_p.add_argument("--scenario", default="thesis.gslqr_robustness_m0",
                       help="scenario whose plant + controller system records the trace")
    pil_p.add_argument("--generated", action="store_true",
                       help="a generated trace (--steps, --seed) instead of a co-simulation")
    pil_p.add_argument("--steps", type=int, default=1000, help="samples of the recorded or generated trace")
    pil_p.add_argument("--seed", type=int, default=0,
                       help="seed of the generated trace (--generated)")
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
    sweep_run = sweep_sub.add_parser("run", help="run (or resume) a sweep file (exit 1 when "
                                     "a run failed or crashed)")
    sweep_run.add_argument("spec", help="sweep TOML (e.g. examples/sweeps/vsm_variants_plant.toml)")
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
    """Run one ``exo`` command; argparse exits 2 on a usage error of the command line itself,
    every other failure is printed as ``exo <command>: <message>`` (exit 2 for a usage error,
    1 otherwise)."""
    args = make_parser().parse_args(argv)
    command = " ".join(w for w in (args.exo_command, getattr(args, "what", None)) if w)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"exo {command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure becomes a message (module docstring)
        if args.traceback:
            raise
        message, code, _ = explain(exc)
        print(f"exo {command}: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
