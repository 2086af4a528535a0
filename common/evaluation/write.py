"""report.md, report.json and the figures of an evaluation, and its tables on the console."""

from __future__ import annotations

import datetime
import json
from pathlib import Path

from common.evaluation.figures import bars_figure, drive_figure, paths_figure
from common.evaluation.paper import NOT_BUNDLED, paper_table2
from common.evaluation.recompute import DRIVEN, is_reference
from common.evaluation.report import build_report
from common.evaluation.tables import (RUNS_HEADER, SUBTASK_HEADER, TABLE1_HEADER, TABLE2_HEADER, column_parts,
                                      column_widths, markdown_table, runs_rows, subtask_rows, table1_rows,
                                      table2_rows)
from common.files import write_atomic
from common.schemas import jsonable

NOTE = ("The paper's numbers (its Table I: Llama-4-Scout-17B on a GPU cluster, its own lab, its own ray tracer) "
        "stand beside ours for orientation only: the scene, the radio map, the model and the hardware differ. "
        "Every number is recomputed from the stored path cells against the scenario's own start, goal and G. "
        "Average gain, length and the gaps to DP-WA*'s optimum are means over the runs that meet G (how many: "
        "'meets G'); where no run meets G the runs' own numbers stand in parentheses, marked 'misses G'. "
        "Spread (±) is the sample standard deviation over runs; a single run has none. A SCoTT-DP-WA* run that "
        "fell back to full DP-WA* is not counted in the method's row: its path is full DP-WA*'s, on a line of "
        "its own. Time is each method's own planning time (a solver's search; SCoTT's whole pipeline with its "
        "model calls; SCoTT-DP-WA*'s DP-WA* search inside the focus areas, its model calls are in Table II's "
        "time). Classical methods are deterministic and ran once; SCoTT runs sample (temperature and seed per "
        "run in Table II and the runs). Wall clearance: a path the robot cannot drive without touching a wall is "
        "not a valid path, so a run whose drive collided meets no G, is no success and stands in no mean of the "
        "paths; 'drives failed' counts it (with drives that did not reach the goal or gave no result), and the "
        "robot's gain and tracking error are means over the drives that succeeded.")
SUCCESS = ("success = a complete pipeline (every subtask gave its answer, no error) and a valid path (legal on the "
           "grid, from the scenario's start to its goal, and driven by the robot without touching a wall) "
           "that meets the scenario's G with no repair beyond "
           "snapping to waypoints (recomputed from the stored repairs: a point moved out of an obstacle, a dropped "
           "point, an A* detour, a cut loop or an unreachable join make a run a failure even when its repaired "
           "path meets G). Counted on the model's first answers (no rule re-ask), after the rule re-asks (before "
           "any G round), and after the G rounds. For SCoTT-DP-WA* a run that fell back to full DP-WA* or whose "
           "focus areas had to be widened is no success of the model's areas.")


def write_report(out: Path, gmap, scenarios, chosen, methods: list[str], sites: list[str], records: list[dict],
                 vlm_sites: list[dict]) -> dict:
    """Build the report from the stored runs and write it with its figures into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mine = [r for r in records if r["scenario"] in {s.name for s in chosen} and r["method"] in methods]
    report = build_report(gmap, [s for s in scenarios if s in chosen], mine, methods, sites, scenarios.paper_times_s)
    report["thresholds"] = {s.name: s.threshold for s in chosen}
    report["meta"] = {
        "written": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "scene": scenarios.scene, "map_version": gmap.version, "map_source": gmap.source,
        "vlm_sites": [{"site": v.get("details", {}).get("site"), "model": v.get("details", {}).get("model"),
                       "vision": v.get("details", {}).get("vision")} for v in vlm_sites],
        "runs": len(mine), "note": NOTE, "success": SUCCESS, "paper": NOT_BUNDLED}
    figures = []  # each figure's files: its PNG, then its PDF and SVG
    by, drawn = {}, {}
    for r in mine:
        by.setdefault((r["scenario"], r["method"]), r)  # the first run of each: the one driven
        drawn.setdefault((r["scenario"], r["method"], r.get("site")), r)  # and on each site: the ones drawn
    for s in chosen:
        figures += paths_figure(gmap, s, [r for m in methods for (n, k, _), r in drawn.items()
                                          if (n, k) == (s.name, m)], out / f"paths_{s.name}.png")
        for m in DRIVEN:
            run = by.get((s.name, m))
            if run and run.get("drive") and (run.get("result") or {}).get("cells"):
                figures += drive_figure(gmap, s, run, out / f"drive_{s.name}_{m}.png")
    figures += bars_figure(report, out / "bars.png")
    report["figures"] = [f.name for f in figures]
    write_atomic(out / "report.json", json.dumps(jsonable(report), indent=1, allow_nan=False).encode())
    write_atomic(out / "report.md", markdown(report, scenarios, chosen).encode())
    return report


def sites_line(vlm_sites: list[dict]) -> str:
    """The report's list of VLM sites, a reference site named as one.

    >>> sites_line([{"site": "edge", "model": "smollm2"}, {"site": "reference", "model": "reference-optimum"}])
    'edge (smollm2), reference (a reference, not a model: reference-optimum)'
    """
    return ", ".join(f"{v['site']} ({'a reference, not a model: ' if is_reference(v['model']) else ''}{v['model']})"
                     for v in vlm_sites)


def markdown(report: dict, scenarios, chosen) -> str:
    meta = report["meta"]
    src = meta["map_source"] or {}
    rays = f", {src['samples']:,} rays" if src.get("samples") else ""
    lines = ["# Evaluation: the SCoTT paper's Tables I and II, reproduced through the services", "",
             f"Written {meta['written']}; scene `{meta['scene']}`, map {meta['map_version']} "
             f"({src.get('backend', '?')}{rays}); "
             f"{meta['runs']} runs. VLM sites: " + sites_line(meta["vlm_sites"])
             + ".", "", meta["note"], "",
             "| scenario | start → goal | G |", "| --- | --- | --- |"]
    lines += [f"| {s.name} ({s.title}) | {s.start} → {s.goal} | {s.threshold:g} |" for s in chosen]
    lines += ["", "## Table I: every method", "", meta["paper"], "", markdown_table(TABLE1_HEADER, table1_rows(report)),
              "", "## Table II: SCoTT per VLM site", "", meta["success"], "",
              markdown_table(TABLE2_HEADER, table2_rows(report)) if report["table2"] else "(no SCoTT runs)", ""]
    if not paper_table2():
        lines += ["(The paper's Table II rows are not bundled: no reference rows.)", ""]
    lines += ["## Model calls per subtask: latency and tokens", "",
              markdown_table(SUBTASK_HEADER, subtask_rows(report)) if report["subtasks"] else "(no SCoTT runs)", "",
              "## Figures", ""]
    lines += figure_lines(report["figures"])
    lines += ["", "## Runs", "", markdown_table(RUNS_HEADER, runs_rows(report))]
    return "\n".join(lines) + "\n"


def figure_groups(files: list[str]) -> list[tuple[str, list[str]]]:
    """The report's figure files as (PNG, its vector versions: the files of the same name).

    >>> figure_groups(["paths_path1.png", "paths_path1.pdf", "paths_path1.svg", "bars.png"])
    [('paths_path1.png', ['paths_path1.pdf', 'paths_path1.svg']), ('bars.png', [])]
    """
    return [(png, [f for f in files if f != png and Path(f).stem == Path(png).stem])
            for png in files if png.endswith(".png")]


def figure_lines(files: list[str]) -> list[str]:
    """report.md's figures: each PNG shown, its vector versions linked under it.

    >>> figure_lines(["bars.png", "bars.pdf", "bars.svg"])
    ['![bars.png](bars.png)', '', 'Vector: [bars.pdf](bars.pdf), [bars.svg](bars.svg)', '']
    """
    lines = []
    for png, vector in figure_groups(files):
        lines += [f"![{png}]({png})", ""]
        lines += [f"Vector: {', '.join(f'[{f}]({f})' for f in vector)}", ""] if vector else []
    return lines


def figures_line(files: list[str], out: Path) -> str:
    """The console's list of the figures: each PNG's path with the kinds of its vector versions.

    >>> figures_line(["bars.png", "bars.pdf", "bars.svg"], Path("out"))
    'out/bars.png (+ pdf, svg)'
    """
    return ", ".join(str(out / png) + (f" (+ {', '.join(Path(f).suffix[1:] for f in vector)})" if vector else "")
                     for png, vector in figure_groups(files))


def print_report(report: dict, console) -> None:
    """The tables on the console, each in parts as wide as the console (the key columns repeated in
    each part, no header cut: `column_parts`), then the notes."""
    from rich.table import Table

    for title, header, rows, keys in (("Table I: every method, the paper's rows beside ours", TABLE1_HEADER,
                                       table1_rows(report), 2),
                                      ("Table II: SCoTT per VLM site", TABLE2_HEADER, table2_rows(report), 3),
                                      ("Model calls per subtask: latency and tokens", SUBTASK_HEADER,
                                       subtask_rows(report), 3)):
        if not rows or (header is not TABLE1_HEADER and not report["table2"]):
            continue
        widths = column_widths(header, rows, keys)
        parts = column_parts(header, rows, console.width, keys)
        for n, part in enumerate(parts, 1):
            t = Table(title=title + (f" ({n} of {len(parts)})" if len(parts) > 1 else ""))
            for i in part:
                t.add_column(header[i], width=widths[i], overflow="fold")
            for r in rows:
                t.add_row(*(r[i] for i in part))
            console.print(t)
    console.print(report["meta"]["note"])
    console.print(report["meta"]["paper"])
