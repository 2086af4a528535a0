"""The report's figures as a paper prints them: the scenario grid, the bar chart, the drive figure."""

import numpy as np
import pytest

from common.dtmap import default_gainmap
from common.render import overlays_from_results, render_grid, render_heatmap
from common.render_style import LEVEL_BGR
from common.scenarios import load_scenarios


def colour_bar(img) -> bool:
    """Whether img holds the colour bar: a swatch (at least 200 px) of each of the 11 gain levels."""
    return all((img == level).all(-1).sum() >= 200 for level in LEVEL_BGR)


def test_the_floor_figure_is_a_grid_with_one_colour_bar():
    gmap, scenarios = default_gainmap("floor"), load_scenarios("floor")
    panels = [{"start": s.start, "goal": s.goal, "title": s.label,
               "paths": overlays_from_results([{"method": "astar", "path": [list(s.start), list(s.goal)]}])}
              for s in scenarios]
    img = render_grid(gmap, panels, width=400)
    alone = [render_heatmap(gmap, width=400, legend=False, **p) for p in panels]
    h = alone[0].shape[0]
    assert len(scenarios) == 5 and img.shape == (2 * h, 3 * 400, 3)   # 3 x 2, not one row of five
    for n, a in enumerate(alone):                                        # each map without a colour bar ...
        r, c = divmod(n, 3)
        assert (img[r * h:(r + 1) * h, c * 400:(c + 1) * 400] == a).all()
    legend = img[h:, 2 * 400:]                                           # ... and the one legend in the sixth cell
    assert colour_bar(legend)


def row(label, gain, length, runs=2, meets=2, **extra):
    return {"scenario": "path1", "label": label, "avg_gain": (gain, None), "length": (length, None),
            "all_gain": (gain, None), "all_length": (length, None), "runs": runs, "n": runs, "meets": meets, **extra}


BARS = {"thresholds": {"path1": 0.7},
        "table1": [row("A*", None, None, meets=0, all_gain=(0.31, None), all_length=(7.5, None)),
                   row("DP-WA*", 0.7, 9.7),
                   row("SCoTT-DP-WA*", 0.72, 9.9, runs=3, n=2, meets=1,
                       fallback={"avg_gain": (0.7, None), "length": (9.7, None), "n": 1, "meets": 1})]}


def test_bars_legend_below_the_bars_failed_and_fallback_marked(tmp_path):
    import matplotlib.pyplot as plt

    from common.evaluation.figures import bars_chart, bars_figure
    fig = bars_chart(BARS)
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    for ax in fig.axes:   # the legend lies below both axes, covering no bar
        assert legend.y1 <= ax.get_window_extent().y0
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "G" in labels and "A* (misses G)" in labels
    bars = {c.get_label(): c.patches[0] for c in fig.axes[0].containers if not c.get_label().startswith("_")}
    fallback = bars["SCoTT-DP-WA* fallback: full DP-WA*'s path"]
    assert fallback.get_hatch() == "xx" and fallback.get_facecolor()[:3] == (0.75, 0.75, 0.75)
    assert bars["A* (misses G)"].get_hatch() == "//" and not bars["A* (misses G)"].get_fill()
    assert bars["DP-WA*"].get_hatch() is None
    failed = sorted(t.get_text() for t in fig.axes[0].texts if t.get_gid() == "failed")
    assert failed == ["1/2", "2/2"]    # SCoTT-DP-WA*: 1 of its own 2 runs; A*: both
    plt.close(fig)
    out = bars_figure(BARS, tmp_path / "bars.png")
    assert out == [tmp_path / f"bars.{kind}" for kind in ("png", "pdf", "svg")]
    assert out[0].read_bytes()[:4] == b"\x89PNG" and out[1].read_bytes()[:5] == b"%PDF-"


def test_drive_figure_lines_are_distinct_and_g_is_on_top():
    from common.gainmap import GainMap
    from common.render_frame import heatmap_frame
    from common.robot.figure import EXECUTED_BGR, EXPERIENCED_BGR, PLANNED_BGR, THRESHOLD_BGR, render_drive
    from common.robot.result import DriveResult
    g = GainMap(0.1, (0.0, 0.0), np.full((20, 30), 0.6))
    samples = [[t / 10, 0.3] for t in range(21)]
    # G = the planned average = 0.6: G must still show; the experienced average 0.3 is its own colour
    r = DriveResult("r", True, "", "", 2.0, 0.1, 20.0, 0.0, [], 0.0, 0.0, 0.1, 1.0, 1.0,
                    [[0, 0.5, 1.0, 0], [2, 1.5, 1.0, 0]], [], samples, 0.3, 0.55, 0.6, 0.6, {})
    img = render_drive(g, [[0.5, 1.0], [1.5, 1.0]], r, width=800)
    panel = img[heatmap_frame(g, 800).height:]
    count = lambda region, bgr: int((np.abs(region.astype(int) - bgr).max(-1) <= 30).sum())  # antialiased
    top, plot_h = 30, 110
    v_g = round(top + (1 - 0.6) * (plot_h - 1))
    band = panel[v_g - 2:v_g + 3, 64:640]
    assert count(band, THRESHOLD_BGR) > 50 and count(band, PLANNED_BGR) > 50   # G over the planned avg, both seen
    v_e = round(top + (1 - 0.3) * (plot_h - 1))
    assert count(panel[v_e - 2:v_e + 3, 64:640], EXPERIENCED_BGR) > 50
    assert EXPERIENCED_BGR != EXECUTED_BGR
    keys = panel[:, 660:]   # the legend column: each key line in its own colour
    assert count(keys, EXPERIENCED_BGR) > 5 and count(keys, THRESHOLD_BGR) > 5 and count(keys, EXECUTED_BGR) > 5


def test_plan_figure_of_a_scott_job_shows_its_focus_areas_and_the_fallback():
    """`plan --figure` draws a job through the heatmap service: SCoTT-DP-WA*'s areas and fallback mark."""
    import threading
    from collections import OrderedDict
    from types import SimpleNamespace

    import cv2

    from common.focus import FocusArea
    from services.heatmap.__main__ import HeatmapService
    gmap = default_gainmap("lab")
    result = {"method": "scott-dpwastar", "path": [[-2.5, -1.0], [0.0, 1.0], [2.5, 4.5]], "length": 7.2,
              "avg_gain": 0.71, "fallback": True, "scott": {"focus": {"areas": [{"center": [0.0, 1.0], "radius": 0.8}]}}}
    state = SimpleNamespace(cache=OrderedDict(), lock=threading.Lock(), stats={"rendered": 0, "cache_hits": 0},
                            maps=SimpleNamespace(current=lambda: gmap), key="dt/lab/heatmap",
                            job_result=lambda job, timeout: result)
    png = HeatmapService.render(state, None, {"job": "j1", "width": "800"}).payload
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    paths = overlays_from_results([result])
    assert paths[0].note.startswith("fallback")
    assert (img == render_heatmap(gmap, paths=paths, focus=[FocusArea(0.0, 1.0, 0.8)])).all()
    assert not (img == render_heatmap(gmap, paths=paths)).all()


def test_paths_figure_writes_vector_pdf_and_svg_beside_the_png(tmp_path):
    from common.evaluation.figures import method_look, path_overlays, paths_figure
    from common.evaluation.vector import map_figure
    gmap, s = default_gainmap("lab"), list(load_scenarios())[0]
    cells = [[10, 9], [11, 9], [12, 10]]
    records = [{"method": "dpwastar", "result": {"cells": cells, "length": 0.26, "avg_gain": 0.4}},
               {"method": "scott-dpwastar", "result": {"cells": cells, "length": 0.26, "avg_gain": 0.4,
                                                       "fallback": True}}]
    out = paths_figure(gmap, s, records, tmp_path / "paths_path1.png")
    assert out == [tmp_path / f"paths_path1.{kind}" for kind in ("png", "pdf", "svg")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paths_path1.pdf", "paths_path1.png", "paths_path1.svg"]
    assert (tmp_path / "paths_path1.pdf").read_bytes()[:5] == b"%PDF-"
    svg = (tmp_path / "paths_path1.svg").read_text()
    assert "<path" in svg and "fallback DP-WA*" in svg          # vector paths; the text as text
    fig = map_figure(gmap, path_overlays(gmap, records), start=s.start, goal=s.goal)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines() if not line.get_label().startswith("_")}
    assert set(lines) == {"DP-WA*: 0.26 m, gain 0.40", "fallback DP-WA*: 0.26 m, gain 0.40", "start", "goal"}
    fell, dp = lines["fallback DP-WA*: 0.26 m, gain 0.40"], lines["DP-WA*: 0.26 m, gain 0.40"]
    assert method_look("scott-dpwastar") != method_look("dpwastar")     # the fallback in its method's own look,
    assert fell.get_color() != dp.get_color() and fell.get_linewidth() > dp.get_linewidth()  # around DP-WA*'s line
    assert dp.get_path_effects()                                        # cased, in the legend too


def drawn_lines(monkeypatch, tmp_path, records) -> dict:
    """The paths of `paths_figure`'s vector figure of these runs: legend label -> (colour, width, dashes)."""
    from common.evaluation import figures, vector
    seen = []
    monkeypatch.setattr(vector, "save_vector", lambda fig, png: seen.append(fig) or [])
    figures.paths_figure(default_gainmap("lab"), list(load_scenarios())[0], records, tmp_path / "p.png")
    return {line.get_label().split(":")[0]: (line.get_color(), line.get_linewidth(), line.get_linestyle())
            for line in seen[0].axes[0].get_lines() if line.get_label() not in ("start", "goal")}


def test_a_method_has_one_look_in_every_panel_and_figure(monkeypatch, tmp_path):
    """DP-WA* drawn alone, after a method without a path, or after A* and N-WA*: the same colour, width and dashes,
    its place in the method registry's; the floor grid (`cases`, common/scenarios.py) draws the same looks."""
    from common import methods
    from common.evaluation.figures import method_look
    from common.render_style import PATH_BGR

    def run(method, cells=((10, 9), (11, 9), (12, 10))):
        return {"method": method, "result": {"cells": [list(c) for c in cells], "length": 0.3, "avg_gain": 0.4}}
    none = {"method": "astar", "result": {"cells": None}}
    figures = [drawn_lines(monkeypatch, tmp_path, recs) for recs in
               ([run("dpwastar")], [none, run("dpwastar")], [run("astar"), run("nwastar"), run("dpwastar")],
                [run("scott"), run("dpwastar"), run("scott-dpwastar")])]
    assert len({f["DP-WA*"] for f in figures}) == 1                     # one look, wherever DP-WA* stands
    assert figures[2]["N-WA*"][2] == "--" and figures[0]["DP-WA*"][2] == "-"  # N-WA* dashed, DP-WA* not
    assert len({f["SCoTT-DP-WA*"] for f in figures[3:]} | {figures[3]["DP-WA*"], figures[3]["SCoTT"]}) == 3
    # the floor grid's overlays (one per solver method, in the registry's order) take the same looks
    grid = overlays_from_results([{"method": m, "path": [[0, 0], [1, 1]]} for m in methods.names("solver")])
    assert [(o.color, o.style) for o in grid] == [method_look(m) for m in methods.names("solver")]
    assert method_look("dpwastar") == (PATH_BGR[2], 2) and method_look("no-such-method")[1] == len(methods.NAMES)


def drive_record(gmap):
    """A stored DP-WA* run and its drive: the path followed 3 cm off, one collision on the way."""
    from common.robot.result import DriveResult
    cells = [[10 + k, 9] for k in range(12)]
    xy = [gmap.position(i, j) for i, j in cells]
    drive = DriveResult("r1", True, "", "", 1.2, 1.0, 1.0, 0.0, [{"t": 0.5, "x": float(xy[5][0]), "y": float(xy[5][1]),
                        "with": "wall"}], 0.03, 0.03, 0.1, 1.2, 1.2,
                        [[k / 10, float(x), float(y) + 0.03, 0.0] for k, (x, y) in enumerate(xy)], [],
                        [[k / 10, 0.3] for k in range(12)], 0.3, 0.3, 0.6, 0.6, {}).to_dict()
    return {"method": "dpwastar", "result": {"cells": cells, "length": 1.2, "avg_gain": 0.6}, "drive": drive}


def test_the_drive_figure_is_written_as_png_pdf_and_svg(tmp_path):
    from common.evaluation.figures import drive_figure
    from common.evaluation.vector import drive_plot
    from common.robot.result import DriveResult
    gmap, s = default_gainmap("lab"), list(load_scenarios())[0]
    record = drive_record(gmap)
    out = drive_figure(gmap, s, record, tmp_path / "drive_path1_dpwastar.png")
    assert out == [tmp_path / f"drive_path1_dpwastar.{kind}" for kind in ("png", "pdf", "svg")]
    assert out[0].read_bytes()[:4] == b"\x89PNG" and out[1].read_bytes()[:5] == b"%PDF-"
    svg = out[2].read_text()
    for text in ("executed (true)", "collision", "experienced avg", "G (threshold) 0.60", "tracking error rms 3.0 cm"):
        assert text in svg, text                                        # the PNG's words, as text
    drive = DriveResult(**{k: v for k, v in record["drive"].items() if k in DriveResult.__dataclass_fields__})
    fig = drive_plot(gmap, [[0.0, 0.0], [1.0, 0.0]], drive)
    top, panel = (ax for ax in fig.axes if ax.get_legend())
    lines = {line.get_label(): line for line in top.get_lines()}
    assert lines["collision"].get_marker() == "x" and list(lines["collision"].get_xdata()) == [drive.collisions[0]["x"]]
    assert lines["executed (true)"].get_ydata()[0] == pytest.approx(drive.trajectory[0][2])
    levels = {line.get_label(): line for line in panel.get_lines()}
    assert [(k, levels[k].get_ydata()[0]) for k in ("planned avg", "experienced avg", "G")] == \
        [("planned avg", 0.6), ("experienced avg", 0.3), ("G", 0.6)]
    assert levels["G"].get_zorder() > levels["planned avg"].get_zorder()   # G on top where it equals an average
    assert len(panel.patches) == len(drive.gain_samples)                   # a bar per sample
