"""``exo report``: one HTML page from the scenario results (``build/scenarios/<name>/``).

For every scenario directory with a ``metrics.json`` written by
:func:`orchestrator.scenario.run_scenario`: the title, source and description, a table of our
metrics beside the seed's value and the requirement (pass/fail, agreement with the seed within
the tolerance the scenario file states), the sentence on where the model legitimately differs,
and the scenario's PNG figures (copied next to the page so the page can be moved). A scenario
that failed to run (``error.txt``) is listed with its error.
"""

from __future__ import annotations

import html
import json
import math
import shutil
from pathlib import Path
from typing import Any

from orchestrator.paths import BUILD_DIR

_CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #eee; }
.pass { background: #d8f0d8; } .fail { background: #f6d5d5; } .na { color: #777; }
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


def _verdict(v: bool | None, yes: str = "pass", no: str = "fail") -> str:
    if v is None:
        return '<td class="na">-</td>'
    return f'<td class="{"pass" if v else "fail"}">{yes if v else no}</td>'


def collect(results: Path) -> list[tuple[str, Path, dict[str, Any] | None, str | None]]:
    """(name, directory, metrics document or None, error or None) per scenario directory."""
    found = []
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        doc, err = None, None
        if (d / "metrics.json").is_file():
            doc = json.loads((d / "metrics.json").read_text())
            if "comparison" not in doc:
                continue
        elif (d / "error.txt").is_file():
            err = (d / "error.txt").read_text().strip()
        else:
            continue
        name = doc["comparison"]["name"] if doc else d.name
        found.append((name, d, doc, err))
    return found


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
        raise FileNotFoundError(f"no scenario results (metrics.json) under {results}")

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
        n_req = [r for r in rows if r.get("pass") is not None]
        n_pass = sum(1 for r in n_req if r["pass"])
        n_agree = [r for r in rows if r.get("agrees") is not None]
        summary.append(
            f'<tr><td><a href="#{anchor}">{anchor}</a></td><td>{html.escape(c["title"])}</td>'
            f'<td>{n_pass}/{len(n_req)} requirements met</td>'
            f'<td>{sum(1 for r in n_agree if r["agrees"])}/{len(n_agree)} agree with the seed'
            '</td></tr>')
        table = [('<table><tr><th>metric</th><th>ours</th><th>seed</th><th>seed says</th>'
                 '<th>agrees (tolerance)</th><th>requirement</th><th>pass</th></tr>')]
        for r in rows:
            req = r.get("requirement")
            req_text = "-" if not req else html.escape(
                f'{req["relation"]} {req["value"]} ({req.get("text", "")})')
            tol = r.get("agree_tolerance")
            agree_cell = _verdict(r.get("agrees"), "yes", "no")
            if tol is not None:
                agree_cell = agree_cell.replace("</td>", f" (&plusmn;{_fmt(tol)})</td>")
            unit = f' {html.escape(r["unit"])}' if r.get("unit") else ""
            table.append(f'<tr><td>{html.escape(r["key"])}</td><td>{_fmt(r["ours"])}{unit}</td>'
                         f'<td>{_fmt(r.get("seed"))}</td><td>{html.escape(r.get("seed_text", ""))}'
                         f'</td>{agree_cell}<td>{req_text}</td>{_verdict(r.get("pass"))}</tr>')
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
            "<p>Co-simulation of the seeds' experiments (orchestrator/scenarios). Ours beside the "
            "seed's value and the thesis requirement (Tables 2.1/2.2); a requirement passes when "
            "our value meets it; agreement with the seed uses the tolerance each scenario file "
            "states.</p><table><tr><th>scenario</th><th>title</th><th>requirements</th>"
            "<th>seed</th></tr>" + "".join(summary) + "</table>" + "".join(body)
            + "</body></html>\n")
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path
