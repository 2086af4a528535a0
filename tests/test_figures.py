"""The report's figures as a paper prints them: the scenario grid, the bar chart, the drive figure."""

import numpy as np

from common.dtmap import default_gainmap
from common.render import LEVEL_BGR, overlays_from_results, render_grid, render_heatmap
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
    assert out.read_bytes()[:4] == b"\x89PNG" and (tmp_path / "bars.pdf").read_bytes()[:5] == b"%PDF-"


def test_drive_figure_lines_are_distinct_and_g_is_on_top():
    from common.gainmap import GainMap
    from common.render import heatmap_frame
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
    from common.evaluation.figures import paths_figure
    from common.evaluation.vector import map_figure
    gmap, s = default_gainmap("lab"), list(load_scenarios())[0]
    cells = [[10, 9], [11, 9], [12, 10]]
    records = [{"method": "dpwastar", "result": {"cells": cells, "length": 0.26, "avg_gain": 0.4}},
               {"method": "scott-dpwastar", "result": {"cells": cells, "length": 0.26, "avg_gain": 0.4,
                                                       "fallback": True}}]
    out = paths_figure(gmap, s, records, tmp_path / "paths_path1.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paths_path1.pdf", "paths_path1.png", "paths_path1.svg"]
    assert (tmp_path / "paths_path1.pdf").read_bytes()[:5] == b"%PDF-" and out.suffix == ".png"
    svg = (tmp_path / "paths_path1.svg").read_text()
    assert "<path" in svg and "fallback DP-WA*" in svg          # vector paths; the text as text
    from common.evaluation.figures import drawn_paths
    from common.render import overlays_from_results
    fig = map_figure(gmap, overlays_from_results(drawn_paths(gmap, records)), start=s.start, goal=s.goal)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines() if not line.get_label().startswith("_")}
    assert set(lines) == {"DP-WA*: 0.26 m, gain 0.40", "fallback DP-WA*: 0.26 m, gain 0.40", "start", "goal"}
    assert lines["fallback DP-WA*: 0.26 m, gain 0.40"].get_linestyle() == "--"   # dashed: its style
    assert lines["DP-WA*: 0.26 m, gain 0.40"].get_path_effects()                  # cased, in the legend too
