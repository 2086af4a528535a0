"""The report's figures: each scenario's paths over the heatmap with SCoTT's focus areas (the
paper's Figs. 4-6), planned vs executed trajectory (Fig. 5), and a bar chart of gain and length
per method (matplotlib, the field's plotting library, headless through its Agg backend).

Every path is drawn from its stored cells and named by the paper's method name, in its method's one
look (colour and line style by its place in the method registry, the same in every figure); a
SCoTT-DP-WA* run that fell back is labelled as full DP-WA*'s fallback, a reference site's run as a
reference.  Every figure is a PNG with its vector versions (PDF, SVG: common/evaluation/vector.py) beside it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common import methods
from common.evaluation.recompute import FOCUSED, is_reference, title
from common.focus import FocusArea


def focus_of(result: dict | None) -> list[FocusArea]:
    """SCoTT's focus areas from a result (the "scott" part), as discs.

    >>> focus_of({"scott": {"focus": {"areas": [{"center": [0.0, 1.0], "radius": 0.6}]}}})
    [FocusArea(x=0.0, y=1.0, radius=0.6)]
    >>> focus_of({"method": "astar"})
    []
    """
    scott = (result or {}).get("scott") or {}
    focus = scott.get("focus") or {}
    areas = focus.get("areas", []) if isinstance(focus, dict) else focus
    return [FocusArea(float(a["center"][0]), float(a["center"][1]), float(a["radius"])) for a in areas or []]


# The heatmap's legend holds about 12 characters: a fallback's or a reference's path gets a short
# name there, spelled out in a caption under the figure.
FALLBACK = ("SCoTT-DP-WA* fallback: full DP-WA*'s path", "fallback DP-WA*",
            "fallback DP-WA*: SCoTT-DP-WA*'s focus areas admitted no feasible path; this is full DP-WA*'s path, "
            "not the method's")
REFERENCE = {"scott": "reference SCoTT", "scott-dpwastar": "ref. SCoTT-DP"}
REFERENCE_NOTE = "a reference site: a stand-in answering from DP-WA*'s optimum, not a model"


def _kind(record: dict) -> str | None:
    result = record.get("result") or {}
    if record["method"] in FOCUSED and result.get("fallback"):
        return "fallback"
    calls = (result.get("scott") or {}).get("calls") or []
    return "reference" if any(is_reference(c.get("model")) for c in calls) else None


def path_label(record: dict, short: bool = False) -> str:
    """What a run's path is called in a figure (`short`: in the heatmap's legend).

    >>> fell = {"method": "scott-dpwastar", "result": {"fallback": True}}
    >>> path_label(fell), path_label(fell, short=True)
    ("SCoTT-DP-WA* fallback: full DP-WA*'s path", 'fallback DP-WA*')
    >>> ref = {"method": "scott", "result": {"scott": {"calls": [{"model": "reference-optimum"}]}}}
    >>> path_label(ref), path_label(ref, short=True)
    ('SCoTT (reference, not a model)', 'reference SCoTT')
    >>> path_label({"method": "dpwastar", "result": {}})
    'DP-WA*'
    """
    kind = _kind(record)
    if kind == "fallback":
        return FALLBACK[1] if short else FALLBACK[0]
    if kind == "reference":
        return REFERENCE.get(record["method"], "reference") if short else \
            f"{title(record['method'])} (reference, not a model)"
    return title(record["method"])


def captions(records: list[dict]) -> list[str]:
    """What the legend's short names of these runs' paths mean.

    >>> captions([{"method": "scott-dpwastar", "result": {"fallback": True, "cells": [[0, 0]]}}])[0][:15]
    'fallback DP-WA*'
    """
    out = []
    for r in records:
        kind = _kind(r) if (r.get("result") or {}).get("cells") else None
        text = FALLBACK[2] if kind == "fallback" else \
            f"{path_label(r, short=True)}: {title(r['method'])} on {REFERENCE_NOTE}" if kind == "reference" else None
        if text and text not in out:
            out.append(text)
    return out


def drawn_paths(gmap, records: list[dict]) -> list[dict]:
    """The overlays of a scenario's figure: each record's stored cells in metres, with its (legend) label,
    length and average gain (the label marks a fallback).

    >>> from common.dtmap import default_gainmap
    >>> drawn_paths(default_gainmap("lab"), [{"method": "astar", "result": {"cells": [[10, 9], [11, 9]]}},
    ...                                      {"method": "scott", "result": None}])
    [{'method': 'A*', 'path': [[-2.365, -1.0], [-2.255, -1.0]], 'length': None, 'avg_gain': None}]
    """
    out = []
    for r in records:
        cells = (r.get("result") or {}).get("cells")
        if cells:
            ij = np.array([[int(c[0]), int(c[1])] for c in cells])
            points = gmap.position(ij[:, 0], ij[:, 1])
            out.append({"method": path_label(r, short=True),
                        "path": [[round(float(x), 6), round(float(y), 6)] for x, y in points],
                        "length": r["result"].get("length"), "avg_gain": r["result"].get("avg_gain")})
    return out


def with_caption(img: np.ndarray, lines: list[str]) -> np.ndarray:
    """The image with a white band below it holding `lines` (the legend's short names spelled out).

    >>> with_caption(np.zeros((10, 800, 3), np.uint8), ["a line"]).shape
    (42, 800, 3)
    """
    import cv2

    if not lines:
        return img
    k = img.shape[1] / 800
    row = max(12, round(22 * k))
    band = np.full((row * len(lines) + round(10 * k), img.shape[1], 3), 255, np.uint8)
    for n, line in enumerate(lines):
        cv2.putText(band, line, (round(12 * k), round(row * (n + 1) - 6 * k)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.42 * k, (40, 40, 40), max(1, round(k)), cv2.LINE_AA)
    return np.concatenate([img, band])


def method_look(method: str) -> tuple[tuple[int, int, int], int]:
    """A method's path colour (BGR) and line style (an index into PATH_STYLE), the same in every panel and
    every figure: its place in the method registry (common/methods.py; the order `cases` draws the solver
    methods in), whichever other methods a figure holds; a method this version does not know takes the
    place after the registry's.

    >>> method_look("astar"), method_look("dpwastar")
    (((255, 0, 255), 0), ((255, 255, 255), 2))
    """
    from common.render_style import PATH_BGR, PATH_STYLE

    n = methods.NAMES.index(method) if method in methods.NAMES else len(methods.NAMES)
    return PATH_BGR[n % len(PATH_BGR)], n % len(PATH_STYLE)


def path_overlays(gmap, records: list[dict]) -> list:
    """The paths of a scenario's figure as overlays (common.render.PathOverlay): each record's stored path
    (`drawn_paths`) in its method's look (`method_look`), with its length and average gain in the legend.

    >>> from common.dtmap import default_gainmap
    >>> [(o.label, o.style) for o in path_overlays(default_gainmap("lab"), [
    ...     {"method": "astar", "result": None}, {"method": "dpwastar", "result": {"cells": [[10, 9], [11, 9]]}}])]
    [('DP-WA*', 2)]
    """
    from common.render import PathOverlay, path_note

    drawn = [r for r in records if (r.get("result") or {}).get("cells")]
    return [PathOverlay(d["path"], d["method"], *method_look(r["method"]), path_note(d))
            for r, d in zip(drawn, drawn_paths(gmap, drawn))]


def paths_figure(gmap, scenario, records: list[dict], out: Path, width: int = 800) -> list[Path]:
    """Every method's path of one scenario over the heatmap, each in its method's look, with the first SCoTT
    run's focus areas: the PNG at `out`, then PDF and SVG (vector, common/evaluation/vector.py) beside it;
    the files written, the PNG first."""
    from common.evaluation.vector import map_figure, save_vector
    from common.render import render_heatmap, save_png

    results = [r.get("result") for r in records]
    focus = next((focus_of(r) for r in results if focus_of(r)), [])
    marks = dict(paths=path_overlays(gmap, records), focus=focus, start=scenario.start, goal=scenario.goal,
                 title=scenario.label)
    out = save_png(with_caption(render_heatmap(gmap, width=width, **marks), captions(records)), out)
    return [out, *save_vector(map_figure(gmap, **marks), out)]


def drive_figure(gmap, scenario, record: dict, out: Path, width: int = 800) -> list[Path]:
    """Planned vs executed trajectory with the experienced gain (the paper's Fig. 5): the PNG at `out`
    (common/robot/figure.py), then PDF and SVG beside it (common/evaluation/vector.py); the files written."""
    from common.evaluation.vector import drive_plot, save_vector
    from common.render import save_png
    from common.robot.figure import render_drive
    from common.robot.result import DriveResult

    fields = DriveResult.__dataclass_fields__
    planned = drawn_paths(gmap, [record])[0]["path"]
    drive = DriveResult(**{k: v for k, v in record["drive"].items() if k in fields})
    title = f"{scenario.name}: {path_label(record)} driven"
    out = save_png(render_drive(gmap, planned, drive, width=width, title=title), out)
    return [out, *save_vector(drive_plot(gmap, planned, drive, title=title), out)]


def bar_series(report: dict) -> list[dict]:
    """The bar chart's series: one per Table I row (its label), SCoTT-DP-WA*'s fallbacks as their own
    series (`fallback`: drawn grey and hatched); means over the runs that meet G, with their spread
    (0 where one run); where no run of a row meets G, its runs' own numbers under `misses` (drawn
    hatched, never as a mean that meets G); under `failed` how many of the row's runs are in no bar's
    mean (no path meeting G, a wall hit, an error), of how many.

    >>> t = {"scenario": "path1", "label": "SCoTT-DP-WA*", "avg_gain": (None, None), "length": (None, None),
    ...      "runs": 1, "n": 0, "meets": 0, "fallback": {"avg_gain": (0.75, None), "length": (10.2, None), "n": 1, "meets": 1}}
    >>> [(s["label"], s["length"], s["fallback"], s["failed"]) for s in bar_series({"table1": [t]})]
    [('SCoTT-DP-WA*', {}, False, {}), ("SCoTT-DP-WA* fallback: full DP-WA*'s path", {0: (10.2, 0.0)}, True, {})]
    >>> bar_series({"table1": [{"scenario": "path1", "label": "A*", "meets": 0, "runs": 2, "avg_gain": (None, None),
    ...                         "length": (None, None), "all_gain": (0.31, None), "all_length": (7.5, None)}]})[0]
    {'label': 'A*', 'avg_gain': {}, 'length': {}, 'misses': {'avg_gain': {0: (0.31, 0.0)}, 'length': {0: (7.5, 0.0)}}, \
'fallback': False, 'failed': {0: (2, 2)}}
    """
    scenarios = list(dict.fromkeys(t["scenario"] for t in report["table1"]))
    series: dict[str, dict] = {}
    for t in report["table1"]:
        fell = t.get("fallback")
        parts = [(t["label"], t, False)] + ([(f"{t['label']} fallback: full DP-WA*'s path", fell, True)]
                                            if fell else [])
        for name, part, fallback in parts:
            s = series.setdefault(name, {"label": name, "avg_gain": {}, "length": {}, "misses": {},
                                         "fallback": fallback, "failed": {}})
            i = scenarios.index(t["scenario"])
            runs = part.get("n", part.get("runs", 0))  # n: the part's own runs (a fallback's apart)
            if runs - (part.get("meets") or 0) > 0:
                s["failed"][i] = (runs - (part.get("meets") or 0), runs)
            for key, mine in (("avg_gain", "all_gain"), ("length", "all_length")):
                mean, spread = part[key]
                if mean is not None:
                    s[key][i] = (mean, spread or 0.0)
                elif not part.get("meets") and (part.get(mine) or (None,))[0] is not None:
                    s["misses"].setdefault(key, {})[i] = (part[mine][0], part[mine][1] or 0.0)
    return list(series.values())


FAILED_NOTE = ("k/N: k of the N runs are in no mean (no path meeting G, a wall hit or an error); "
               "hatched: no run met G, the runs' own numbers; grey: the fallback's full DP-WA* path")


def bars_figure(report: dict, out: Path) -> list[Path]:
    """Average gain and length per method and scenario (runs meeting G), spread bars, G dashed; the
    legend under the axes; written as PNG and, beside it, PDF and SVG (vector); the files written."""
    from common.evaluation.vector import save_vector

    fig = bars_chart(report)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return [out, *save_vector(fig, out)]


def bars_chart(report: dict):
    """The bar chart as a matplotlib Figure (bars_figure writes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(t["scenario"] for t in report["table1"]))
    series = bar_series(report)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), dpi=120)
    w = 0.8 / max(1, len(series))
    for ax, (key, name) in zip(axes, (("avg_gain", "average path gain (runs meeting G)"),
                                      ("length", "path length (m) (runs meeting G)"))):
        for k, s in enumerate(series):
            colour = f"C{k % 10}"
            own = {"color": "0.75", "hatch": "xx", "edgecolor": colour} if s["fallback"] else {"color": colour}
            for points, style in ((sorted(s[key].items()), {"label": s["label"], **own}),
                                  (sorted(s["misses"].get(key, {}).items()),
                                   {"hatch": "//", "fill": False, "edgecolor": colour,
                                    "label": None if s[key] else f"{s['label']} (misses G)"})):
                if points:
                    xs = [i + (k - (len(series) - 1) / 2) * w for i, _ in points]
                    ax.bar(xs, [m for _, (m, _) in points], w, yerr=[e for _, (_, e) in points], capsize=2, **style)
            for i, (failed, runs) in sorted(s["failed"].items()):
                x = i + (k - (len(series) - 1) / 2) * w
                top = max([m + e for m, e in (s[key].get(i, (0, 0)), s["misses"].get(key, {}).get(i, (0, 0)))])
                ax.annotate(f"{failed}/{runs}", (x, top), ha="center", va="bottom", fontsize=6, color="0.3",
                            gid="failed")
        ax.set_xticks(range(len(scenarios)), scenarios)
        ax.set_ylabel(name)
        ax.grid(axis="y", alpha=0.3)
    for i, s in enumerate(scenarios):
        G = report.get("thresholds", {}).get(s)
        if G is not None:
            axes[0].hlines(G, i - 0.45, i + 0.45, colors="k", linestyles="dashed", linewidth=1,
                           label="G" if i == 0 else None)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 0.03), ncol=min(4, max(1, len(labels))),
               fontsize=7, frameon=False)
    fig.text(0.5, 0.005, FAILED_NOTE, ha="center", va="bottom", fontsize=6, color="0.3")
    rows = -(-len(labels) // 4)
    fig.tight_layout(rect=(0, 0.07 + 0.045 * rows, 1, 1))  # the legend below the axes, never over the bars
    return fig
