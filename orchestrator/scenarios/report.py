"""``exo report``: one HTML page from the scenario results (``build/scenarios/<name>/``).

For every scenario directory with a ``metrics.json`` written by
:func:`orchestrator.scenarios.run.run_scenario`: the title, source and description, a table of our
metrics beside the seed's value and the requirement (pass/fail, agreement with the seed within
the tolerance the scenario file states), the sentence on where the model legitimately differs,
and the scenario's PNG figures (copied next to the page so the page can be moved). A scenario
that failed to run (``error.txt``) is listed with its error.

Verdict cells carry a class a reader (and a test) can rely on: ``pass`` (requirement met, agrees
with the seed), ``fail`` (FAIL, DISAGREES), ``undetermined`` (a chirp bandwidth whose bound does
not decide it) and ``na`` (no requirement, "no seed value", "not compared"). A metric without a
number says why (e.g. "not reached within the chirp") instead of printing 0 or a dash.
"""

from __future__ import annotations

import html
import json
import math
import shutil
from pathlib import Path
from typing import Any

from orchestrator.common.paths import BUILD_DIR

_CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #eee; }
.pass { background: #d8f0d8; } .fail { background: #f6d5d5; font-weight: bold; }
.undetermined { background: #fdf0c8; } .na { color: #777; }
.why { color: #555; font-size: 0.85em; }
img { max-width: 100%; border: 1px solid #ddd; margin: 4px 0; }
.note { background: #fff8dc; padding: 4px 8px; border-left: 3px solid #e0c060; }
pre { white-space: pre-wrap; background: #f4f4f4; padding: 6px; }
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
                        f'run:</p><pre>{html.escape(err or "")}</pre>')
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
        table = [('<table><tr><th>metric</th><th>ours</th><th>seed</th><th>seed says</th>'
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
        table.append("</table>")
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
              f'runs: {", ".join(c.get("runs", []))}); results: <code>{html.escape(str(d))}</code>'
              '</p>' + "".join(figs))
    for title, png in extra or []:
        if png.is_file():
            dst = figdir / png.name
            shutil.copyfile(png, dst)
            body.append(f'<h2>{html.escape(title)}</h2><img src="figures/{html.escape(dst.name)}">')
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>Exoskeleton scenarios"
            f"</title><style>{_CSS}</style></head><body><h1>Scenario report</h1>"
            "<p>Co-simulation of the seeds' experiments (orchestrator/scenarios/library). Ours beside the "
            "seed's value and the thesis requirement (Tables 2.1/2.2); a requirement passes when "
            "our value meets it. Agreement with the seed uses a tolerance fixed in the scenario "
            "file before the run from the seed's own uncertainty (its repeated readings, the "
            "resolution of the printed number or of its figure reading, a stated accuracy; "
            "rule in orchestrator/scenarios/definition.py); where the seed gives no number the table says "
            "so.</p><table><tr><th>scenario</th><th>title</th><th>requirements</th>"
            "<th>seed</th></tr>" + "".join(summary) + "</table>" + "".join(body)
            + "</body></html>\n")
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
