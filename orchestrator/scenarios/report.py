"""``exo report``: one HTML page from the scenario results (``build/scenarios/<name>/``).

For every scenario directory with a ``metrics.json`` written by
:func:`orchestrator.scenarios.run.run_scenario`: the title, source and description, a table of our
metrics beside the seed's value and the requirement (pass/fail, agreement with the seed within
the tolerance the scenario file states), the sentence on where the model legitimately differs,
and the scenario's PNG figures (copied next to the page so the page can be moved). A scenario
that failed to run (``error.txt``) is listed with its error.

What makes a page traceable: its head says when it was written, by which exo version and tools,
from which git commit of this repository (``git rev-parse HEAD`` and whether tracked files
were modified; "unknown" outside a git checkout), and lists every FMU the runs used with the
SHA-256 recorded at run time (and whether the file now on disk still has it); every scenario
links its results folder, its ``metrics.json`` and time series, and says when, with which
version and at which commit it ran (recorded in ``metrics.json`` under
``config.provenance``). The page fits narrow windows: a viewport meta tag, and tables scroll
sideways inside their own box instead of widening the page.

:func:`requirement_failures` lists the FAIL verdicts of a metrics document (``--strict`` of
``exo scenario run`` and ``exo report``).

Verdict cells carry a class a reader (and a test) can rely on: ``pass`` (requirement met, agrees
with the seed), ``fail`` (FAIL, DISAGREES), ``undetermined`` (a chirp bandwidth whose bound does
not decide it) and ``na`` (no requirement, "no seed value", "not compared"). A metric without a
number says why (e.g. "not reached within the chirp") instead of printing 0 or a dash.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import urllib.parse
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from orchestrator import __version__
from orchestrator.common.paths import BUILD_DIR
from orchestrator.common.results import sha256_file, source_revision, tool_versions

_CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       color: #222; }
.scroll { overflow-x: auto; max-width: 100%; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
code { overflow-wrap: anywhere; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #eee; }
.pass { background: #d8f0d8; } .fail { background: #f6d5d5; font-weight: bold; }
.undetermined { background: #fdf0c8; } .na { color: #777; }
.why { color: #555; font-size: 0.85em; }
.changed { background: #fdf0c8; }
img { max-width: 100%; border: 1px solid #ddd; margin: 4px 0; }
.note { background: #fff8dc; padding: 4px 8px; border-left: 3px solid #e0c060; }
pre { white-space: pre-wrap; overflow-wrap: anywhere; background: #f4f4f4; padding: 6px; }
@media (max-width: 640px) {
  body { margin: 0.5em auto; padding: 0 0.5em; }
  h1 { font-size: 1.4em; } h2 { font-size: 1.15em; }
  table { font-size: 0.85em; }
}
"""


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return "-" if not math.isfinite(float(v)) else f"{float(v):.4g}"
    return html.escape(str(v))


_CLASS = {"PASS": "pass", "AGREES": "pass", "FAIL": "fail", "DISAGREES": "fail",
          "UNDETERMINED": "undetermined"}


def _cell(verdict: str | None, extra: str = "") -> str:
    """A verdict cell: the verdict word in its class (see the module docstring)."""
    if verdict is None:
        return '<td class="na">-</td>'
    cls = _CLASS.get(verdict, "na")
    return f'<td class="{cls}">{html.escape(verdict)}{extra}</td>'


def _requirement_verdict(r: dict[str, Any]) -> str | None:
    if "requirement_verdict" in r:
        return r["requirement_verdict"]
    return None if r.get("pass") is None else ("PASS" if r["pass"] else "FAIL")


def _seed_verdict(r: dict[str, Any]) -> str | None:
    if "seed_verdict" in r:
        return None if r["seed_verdict"] is None else str(r["seed_verdict"])
    if r.get("agrees") is None:
        return "no seed value" if r.get("seed") is None else "not compared"
    return "AGREES" if r["agrees"] else "DISAGREES"


def _ours(r: dict[str, Any]) -> str:
    unit = f' {html.escape(r["unit"])}' if r.get("unit") else ""
    if r.get("ours") is None or not math.isfinite(float(r["ours"])):
        text = html.escape(r.get("status") or "no value")
        return f'<td class="na">{text}</td>'
    extra = ""
    if r.get("status"):
        extra += f'<div class="why">{html.escape(r["status"])}</div>'
    if r.get("mask_kept") is not None:
        extra += (f'<div class="why">mask {html.escape(str(r.get("mask", "")))} kept '
                  f'{100.0 * float(r["mask_kept"]):.0f} % of the window</div>')
    return f'<td>{_fmt(r["ours"])}{unit}{extra}</td>'


def _seed(r: dict[str, Any], verdict: str | None) -> str:
    """The seed cell; ``verdict``: the row's seed verdict (:func:`_seed_verdict`)."""
    bound = r.get("seed_bound")
    if r.get("seed") is not None:
        return f'<td>{_fmt(r["seed"])}</td>'
    if bound:
        return f'<td>{html.escape(bound["relation"])} {_fmt(bound["value"])}</td>'
    if verdict is None:
        return '<td class="na">-</td>'
    return '<td class="na">no seed value</td>'


def requirement_failures(name: str, doc: Mapping[str, Any]) -> list[str]:
    """One sentence per metric of a metrics document (``run_scenario``'s, or its
    ``metrics.json``) whose requirement verdict is FAIL, naming the scenario and the metric."""
    out = []
    for r in doc.get("comparison", {}).get("rows", []):
        if _requirement_verdict(r) != "FAIL":
            continue
        req = r.get("requirement") or {}
        unit = f' {r["unit"]}' if r.get("unit") else ""
        ours = r.get("ours")
        value = (f"= {float(ours):.6g}{unit}" if ours is not None and math.isfinite(float(ours))
                 else f'has no value ({r.get("status") or "not computed"})')
        need = (f'{"|ours| " if req.get("magnitude") else ""}{req.get("relation", "")} '
                f'{req.get("value", "")}{unit}')
        text = f' ({req["text"]})' if req.get("text") else ""
        out.append(f"{name}: {r['key']} {value}, requirement {need}{text}: FAIL")
    return out


def _link(target: Path, base: Path, text: str | None = None) -> str:
    """A link to ``target`` relative to the page's directory ``base`` (page and results can
    move together); a file URI where no relative path exists (another drive)."""
    try:
        rel = Path(os.path.relpath(target.resolve(), base.resolve())).as_posix()
        href = urllib.parse.quote(rel) + ("/" if target.is_dir() else "")
    except ValueError:
        href = target.resolve().as_uri()
    return f'<a href="{html.escape(href)}">{html.escape(text or str(target))}</a>'


def _revision(rev: Mapping[str, Any] | None) -> str:
    """A git revision (``results.source_revision``) as HTML."""
    if not rev or rev.get("commit") in (None, "unknown"):
        return "unknown (not a git checkout)"
    text = f'<code>{html.escape(str(rev["commit"]))}</code>'
    if rev.get("dirty"):
        text += " with uncommitted changes (tracked files modified)"
    return text


def _fmus_used(entries: list[tuple[str, Path, dict[str, Any] | None, str | None]]
               ) -> dict[tuple[str, str], dict[str, Any]]:
    """{(path, SHA-256 at run time): {fmi_version, kinds, users}} over every run's
    configuration in the metrics documents."""
    used: dict[tuple[str, str], dict[str, Any]] = {}
    for name, _, doc, _ in entries:
        runs = ((doc or {}).get("config") or {}).get("runs") or {}
        for run, cfg in runs.items():
            for inst, f in ((cfg or {}).get("fmus") or {}).items():
                key = (str(f.get("path")), str(f.get("sha256")))
                e = used.setdefault(key, {"fmi_version": f.get("fmi_version"), "kinds": set(),
                                          "users": []})
                e["kinds"].add(str(f.get("kind")))
                e["users"].append(f"{name} ({inst})" if len(runs) == 1
                                  else f"{name}/{run} ({inst})")
    return used


def _fmu_table(used: dict[tuple[str, str], dict[str, Any]]) -> str:
    rows = [('<div class="scroll"><table><tr><th>FMU</th><th>FMI</th><th>interface</th>'
             '<th>SHA-256 (at run time)</th><th>file now</th><th>used by</th></tr>')]
    now: dict[str, str | None] = {}
    for (path, sha), e in sorted(used.items()):
        if path not in now:
            p = Path(path)
            now[path] = sha256_file(p) if p.is_file() else None
        cur = now[path]
        state = ('<td class="na">not found</td>' if cur is None
                 else '<td>same</td>' if cur == sha
                 else f'<td class="changed">changed: <code>{cur}</code></td>')
        rows.append(f'<tr><td>{html.escape(Path(path).name)}<div class="why"><code>'
                    f'{html.escape(path)}</code></div></td>'
                    f'<td>{html.escape(str(e["fmi_version"]))}</td>'
                    f'<td>{html.escape(", ".join(sorted(e["kinds"])))}</td>'
                    f'<td><code>{html.escape(sha)}</code></td>{state}'
                    f'<td>{html.escape(", ".join(e["users"]))}</td></tr>')
    rows.append("</table></div>")
    return "".join(rows)


def _run_provenance(doc: Mapping[str, Any]) -> str:
    prov = (doc.get("config") or {}).get("provenance")
    if not prov:
        return "When and from which commit it ran: not recorded (results written before exo " \
               "recorded it)."
    return (f'Ran {html.escape(str(prov.get("date")))} with exo '
            f'{html.escape(str(prov.get("exo")))}, git commit {_revision(prov.get("git"))}.')


def _result_links(d: Path, base: Path) -> str:
    files = [p for p in (d / "metrics.json", d / "error.txt") if p.is_file()]
    files += sorted(d.glob("*.parquet")) + sorted(d.glob("*.csv"))
    return (f'results: {_link(d, base)}'
            + (f' ({", ".join(_link(p, base, p.name) for p in files)})' if files else ""))


def collect(results: Path) -> list[tuple[str, Path, dict[str, Any] | None, str | None]]:
    """(name, directory, metrics document or None, error or None) per scenario directory:
    the subdirectories of ``results`` (what ``exo scenario run --all`` writes), or ``results``
    itself when it is one scenario's directory (``exo scenario run NAME --out DIR``)."""
    found = []
    if (one := _scenario_dir(results)) is not None:
        return [one]
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        if (entry := _scenario_dir(d)) is not None:
            found.append(entry)
    return found


def _scenario_dir(d: Path) -> tuple[str, Path, dict[str, Any] | None, str | None] | None:
    """(name, directory, metrics document or None, error or None) of one scenario's
    result directory, None when ``d`` is not one."""
    doc, err = None, None
    if (d / "metrics.json").is_file():
        try:
            doc = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            err = f"{d / 'metrics.json'} is not a readable metrics document: {exc}"
            return d.name, d, None, err
        if not isinstance(doc, dict) or "comparison" not in doc:
            return None
    elif (d / "error.txt").is_file():
        err = (d / "error.txt").read_text(errors="replace").strip()
    else:
        return None
    name = doc["comparison"]["name"] if doc else d.name
    return name, d, doc, err


def write_report(results: Path = BUILD_DIR / "scenarios", out: Path | None = None,
                 extra: list[tuple[str, Path]] | None = None) -> Path:
    """Write ``out/report.html`` (default: ``results/report.html``) and return its path.
    ``extra``: further (title, PNG) figures to include (e.g. the section 3.2.3 demo)."""
    results = Path(results)
    if not results.is_dir():
        raise FileNotFoundError(f"{results} does not exist; run `exo scenario run --all` first")
    out = Path(out) if out else results
    out.mkdir(parents=True, exist_ok=True)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    entries = collect(results)
    if not entries:
        raise FileNotFoundError(f"no scenario results (metrics.json) under {results}: expected "
                                "one scenario's directory (its metrics.json) or a directory of "
                                "them (`exo scenario run --all --out DIR`)")

    summary = []
    body = []
    for name, d, doc, err in entries:
        anchor = html.escape(name)
        if doc is None:
            summary.append(f'<tr><td><a href="#{anchor}">{anchor}</a></td>'
                           '<td class="fail" colspan="3">did not run</td></tr>')
            body.append(f'<h2 id="{anchor}">{anchor}</h2><p class="fail">The scenario did not '
                        f'run:</p><pre>{html.escape(err or "")}</pre>'
                        f'<p>{_result_links(d, out)}</p>')
            continue
        c = doc["comparison"]
        rows = c["rows"]
        req_v = [_requirement_verdict(r) for r in rows]
        seed_v = [_seed_verdict(r) for r in rows]
        n_req = sum(1 for v in req_v if v is not None)
        n_cmp = sum(1 for v in seed_v if v in _CLASS)
        req_sum = f'{req_v.count("PASS")}/{n_req} requirements met'
        if req_v.count("FAIL"):
            req_sum += f', <b>{req_v.count("FAIL")} FAIL</b>'
        if req_v.count("UNDETERMINED"):
            req_sum += f', {req_v.count("UNDETERMINED")} undetermined'
        seed_sum = f'{seed_v.count("AGREES")}/{n_cmp} agree with the seed'
        if seed_v.count("UNDETERMINED"):
            seed_sum += f', {seed_v.count("UNDETERMINED")} undetermined'
        if seed_v.count("no seed value"):
            seed_sum += f'; {seed_v.count("no seed value")} with no seed value'
        req_cls = "fail" if "FAIL" in req_v else "pass" if n_req else "na"
        seed_cls = ("fail" if "DISAGREES" in seed_v else "na" if not n_cmp
                    else "pass" if seed_v.count("AGREES") == n_cmp else "undetermined")
        summary.append(
            f'<tr><td><a href="#{anchor}">{anchor}</a></td><td>{html.escape(c["title"])}</td>'
            f'<td class="{req_cls}">{req_sum}</td><td class="{seed_cls}">{seed_sum}</td></tr>')
        table = [('<div class="scroll"><table><tr><th>metric</th><th>ours</th><th>seed</th><th>seed says</th>'
                 '<th>agrees (tolerance: why)</th><th>requirement</th><th>verdict</th></tr>')]
        for r, rv, sv in zip(rows, req_v, seed_v, strict=True):
            req = r.get("requirement")
            req_text = "-" if not req else html.escape(
                f'{"|ours| " if req.get("magnitude") else ""}{req["relation"]} {req["value"]} '
                f'({req.get("text", "")})')
            tol = r.get("agree_tolerance")
            tol_text = f" (&plusmn;{_fmt(tol)})" if tol is not None else ""
            if r.get("agree_why"):
                tol_text += f'<div class="why">{html.escape(r["agree_why"])}</div>'
            note = (f'<div class="why">{html.escape(r["note"])}</div>' if r.get("note") else "")
            table.append(f'<tr id="{anchor}.{html.escape(r["key"])}">'
                         f'<td>{html.escape(r["key"])}{note}</td>{_ours(r)}{_seed(r, sv)}'
                         f'<td>{html.escape(r.get("seed_text", ""))}</td>{_cell(sv, tol_text)}'
                         f'<td>{req_text}</td>{_cell(rv)}</tr>')
        table.append("</table></div>")
        m = doc["metrics"]
        figs = []
        for f in c.get("figures", []):
            src = d / f
            if src.is_file():
                dst = figdir / f"{name}_{f}"
                shutil.copyfile(src, dst)
                figs.append(f'<img src="figures/{html.escape(dst.name)}" alt="{html.escape(f)}">')
        body.append(
            f'<h2 id="{anchor}">{anchor}: {html.escape(c["title"])}</h2>'
            f'<p><b>Source:</b> {html.escape(c["source"])}</p>'
            f'<p>{html.escape(c.get("description", ""))}</p>' + "".join(table)
            + (f'<p class="note"><b>Where the model differs:</b> {html.escape(c["note"])}</p>'
               if c.get("note") else "")
            + f'<p>Simulated {_fmt(m.get("simulated_time_s"))} s in '
              f'{_fmt(m.get("wall_time_s"))} s ({_fmt(m.get("real_time_factor"))}x real time, '
              f'runs: {", ".join(c.get("runs", []))}); {_result_links(d, out)}. '
              f'{_run_provenance(doc)}</p>' + "".join(figs))
    for title, png in extra or []:
        if png.is_file():
            dst = figdir / png.name
            shutil.copyfile(png, dst)
            body.append(f'<h2>{html.escape(title)}</h2><img src="figures/{html.escape(dst.name)}">')
    tools = tool_versions()
    head = ('<div class="scroll"><table>'
            f'<tr><th>written</th><td>{datetime.now(UTC).isoformat(timespec="seconds")}</td></tr>'
            f'<tr><th>exo</th><td>{html.escape(__version__)} (' + html.escape(", ".join(
                f"{k} {v}" for k, v in tools.items() if k != "exo")) + ')</td></tr>'
            f'<tr><th>git commit</th><td>{_revision(source_revision())}</td></tr>'
            f'<tr><th>results</th><td>{_link(results, out)}</td></tr></table></div>')
    used = _fmus_used(entries)
    fmus = ("<h2>FMUs used</h2>" + _fmu_table(used)) if used else ""
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            "<title>Exoskeleton scenarios"
            f"</title><style>{_CSS}</style></head><body><h1>Scenario report</h1>{head}"
            "<p>Co-simulation of the seeds' experiments (orchestrator/scenarios/library). Ours beside the "
            "seed's value and the thesis requirement (Tables 2.1/2.2); a requirement passes when "
            "our value meets it. Agreement with the seed uses a tolerance fixed in the scenario "
            "file before the run from the seed's own uncertainty (its repeated readings, the "
            "resolution of the printed number or of its figure reading, a stated accuracy; "
            "rule in orchestrator/scenarios/definition.py); where the seed gives no number the table says "
            "so.</p><div class='scroll'><table><tr><th>scenario</th><th>title</th>"
            "<th>requirements</th><th>seed</th></tr>" + "".join(summary) + "</table></div>"
            + fmus + "".join(body) + "</body></html>\n")
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
