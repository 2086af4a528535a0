"""plan_scott / run_scott: SCoTT's three strategic chain-of-thought subtasks, grounded in the DT, with honest accounting.

The model is injected: `ask(messages, schema, *, max_tokens, temperature) -> Answer`.  The run
never raises for a misbehaving model: a failed subtask ends it with what exists (no path, the
coarse path, or a path with some areas unrefined) and says why; bad input raises InputError and
`should_stop()` -> Cancelled.  A repaired path is never reported as the model's own: `model_route`
is true only when nothing beyond snapping to the grid and straight (or equally short) joins was done.

Here: the run's state (`_Run`) and subtasks 1 (the coarse path) and 2 (the focus areas); subtask 3, the
G rounds and the gain-aware joins are `common/scott/refine.py`'s.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from common.errors import InputError
from common.focus import FocusArea, FocusCorridor, focus_mask
from common.gainmap import GainMap
from common.planners.base import PlanRequest, path_metrics
from common.scott.answers import coarse_schema, focus_schema
from common.scott.areas import along, component, spine
from common.scott.calls import Ledger
from common.scott.grounding import Route, route
from common.scott.params import ScottParams
from common.scott.prompts import load_templates
from common.scott.refine import Cell, SubtaskFailed, _Refinement
from common.scott.report import ScottResult, build_result, path_progress
from common.scott.subtasks import coarse_messages, coarse_rules, coarse_summary, focus_messages, focus_rules
from common.scott.textgrid import text_grid

MARKED_POINTS = 64  # most vertices of the coarse path drawn on subtask 2's image (the heatmap query's bound)


def run_scott(*args, **kwargs) -> dict:
    """`plan_scott(...)` as the JSON-able dict: PlanResult's fields plus the "scott" sub-dict.

    >>> from common.scott import replay; gm = GainMap(resolution=0.5, origin=(0, 0), gain=np.full((1, 3), 0.5))
    >>> run_scott(gm, (0, 0), (1, 0), 0.1, replay({"waypoints": 1}), {"max_rounds": 0})["scott"]["errors"][0]["error"]
    'bad_answer'
    """
    return plan_scott(*args, **kwargs).to_dict()


def plan_scott(gmap, start, goal, threshold, ask: Callable, params: ScottParams | dict | None = None, *,
               heatmap_png: bytes | Callable | None = None, should_stop: Callable[[], bool] | None = None,
               emit: Callable[[str, dict], None] | None = None, until: str = "path",
               progress: Callable[[str, float, str], None] | None = None) -> ScottResult:
    """Plan a wireless-aware path with SCoTT; returns a ScottResult: PlanResult's fields plus `scott`.

    `emit(part, message)` is called with "coarse", "focus" and "path" as each subtask ends;
    `progress(subtask, fraction, message)` before each step that asks the model (`fraction` of the run,
    in [0, 1]; the message names the subtask and the area, see `_Run.tell`).
    `heatmap_png`: the image for image mode — a PNG, or `image(path) -> PNG` that draws start, goal
    and (for subtask 2) the coarse path [[x, y], ...] on the heatmap (`common.vlm_image.vlm_heatmap_png`).
    `until="focus"` stops after the focus areas (SCoTT-DP-WA* needs only those): the path is then
    the coarse one.

    >>> from common.dtmap import default_gainmap
    >>> from common.scott.calls import replay
    >>> scot = {"strategy": "straight on", "reasoning": ["the direct route is short"]}
    >>> ask = replay({**scot, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]},
    ...              {**scot, "areas": [{"x": -2.2, "y": -1.0, "explanation": "the middle"}]},
    ...              {**scot, "waypoints": [{"id": "p1", "explanation": "first"}]})
    >>> r = plan_scott(default_gainmap("lab"), (-2.5, -1.0), (-1.5, -1.0), 0.1, ask, {"n_areas": 1, "max_rounds": 0})
    >>> r.method, r.feasible, r.scott["complete"], r.scott["valid"], r.scott["template"]
    ('scott', True, True, True, 'v1')
    """
    t0 = time.perf_counter()
    if until not in ("focus", "path"):
        raise InputError("bad_param", f"until must be 'focus' or 'path', got {until!r}")
    params = params if isinstance(params, ScottParams) else ScottParams.from_dict(params)
    req = PlanRequest(tuple(start) if isinstance(start, (list, tuple)) else start,
                      tuple(goal) if isinstance(goal, (list, tuple)) else goal, threshold)
    start_cell, goal_cell = gmap.snap(*req.start, what="start"), gmap.snap(*req.goal, what="goal")
    if params.text_mode == "image" and not heatmap_png:
        raise InputError("bad_param", "text_mode 'image' needs the heatmap PNG (heatmap_png)")
    grid = text_grid(gmap, params.grid_cell) if params.text_mode == "text" or not heatmap_png else None
    run = _Run(gmap, start_cell, goal_cell, float(threshold), params, load_templates(params.template), grid,
               heatmap_png, Ledger(ask, max_rounds=params.max_rounds, temperature=params.temperature,
                                   seed=None if params.seed < 0 else params.seed,
                                   should_stop=should_stop or (lambda: False)), emit or (lambda part, msg: None),
               until=until, progress=progress or (lambda subtask, fraction, message: None))
    if not component(gmap, start_cell)[goal_cell[1], goal_cell[0]]:
        run.errors.append({"subtask": "coarse", **InputError("unreachable", "goal unreachable from start").to_dict()})
    else:
        run.go()
    return build_result(run, time.perf_counter() - t0)


@dataclasses.dataclass
class _Run(_Refinement):
    """One run's state: what each subtask produced, in travel order, and what grounding changed."""

    gmap: GainMap
    start: Cell
    goal: Cell
    G: float
    p: ScottParams
    templates: object
    grid: object
    png: bytes | Callable | None
    ledger: Ledger
    emit: Callable
    until: str = "path"
    progress: Callable = lambda subtask, fraction, message: None
    errors: list = dataclasses.field(default_factory=list)
    coarse: dict | None = None
    coarse_route: Route | None = None
    anchors: list = dataclasses.field(default_factory=list)     # coarse waypoints, start and goal included
    s: list = dataclasses.field(default_factory=list)           # their metres along the coarse path
    focus: dict | None = None
    areas: list = dataclasses.field(default_factory=list)       # in travel order
    refined: dict = dataclasses.field(default_factory=dict)     # area index -> chosen cells
    refine_log: list = dataclasses.field(default_factory=list)
    g_rounds: list = dataclasses.field(default_factory=list)
    corridor: FocusCorridor | None = None                       # max_distance around the coarse route
    pre_g: list | None = None                                   # the path's cells before a G round changed it
    joined: list | None = None                                  # the path after gain-aware joins (None: none)
    joins: list = dataclasses.field(default_factory=list)
    repairs: dict = dataclasses.field(default_factory=lambda: {"snapped": [], "moved": [], "dropped": []})
    routes: dict = dataclasses.field(default_factory=dict)      # anchors -> their Route (`current`)
    mode_switch: dict | None = None                             # image -> text after a failover (`consult_map`)

    def xy(self, cell) -> tuple[float, float]:
        return self.gmap.point(*cell)

    def points(self, cells) -> list[list[float]]:
        """Waypoints in metres, rounded as every planner's path is."""
        return [[round(x, 6), round(y, 6)] for x, y in map(self.xy, cells)]

    def go(self):
        try:
            self.run_coarse()
            self.run_focus()
            if self.until == "path":
                self.run_refine()
                self.meet_g()
                self.join_for_g()
        except SubtaskFailed as f:
            self.errors.append({"subtask": f.subtask, **f.where, **f.error.to_dict()})
        if self.coarse is not None:
            self.emit("path", path_progress(self))

    def tell(self, subtask: str, fraction: float, what: str) -> None:
        """Progress before a step: 'subtask 3 of 3 (refine): area 2 of 4' — the subtasks this run has (two
        when it stops at the focus areas), the fraction of the run done, what the model is asked."""
        subtasks = ("coarse", "focus", "refine")
        if subtask in subtasks:
            what = f"subtask {subtasks.index(subtask) + 1} of {2 if self.until == 'focus' else 3} ({subtask}): {what}"
        self.progress(subtask, fraction, what)

    def consult(self, subtask, messages, schema, rules, max_tokens, area=None, label=""):
        out = self.ledger.consult(subtask, messages, schema, rules, max_tokens=max_tokens, area=area, label=label)
        if out.value is None and out.error is None:
            out.error = InputError("bad_answer", f"{subtask}: no usable answer after {self.p.max_rounds + 1} "
                                                 f"call(s): {'; '.join(out.problems)}")
        return out

    def consult_map(self, subtask, build, schema, rules, max_tokens):
        """`consult` with `build()`'s prompt; a site that reads no images (`no_vision`: the ask failed over to
        a text-only one) in auto mode: the run goes on in text mode, the prompt rebuilt, asked again."""
        out = self.consult(subtask, build(), schema, rules, max_tokens)
        if out.error is not None and out.error.code == "no_vision" and self.grid is None and self.p.text_mode == "auto":
            self.grid = text_grid(self.gmap, self.p.grid_cell)
            self.mode_switch = {"subtask": subtask, "from": "image", "to": "text", "reason": out.error.message}
            out = self.consult(subtask, build(), schema, rules, max_tokens)
        return out

    # -- subtask 1 --------------------------------------------------------------------------------
    def run_coarse(self):
        gm, p = self.gmap, self.p
        self.tell("coarse", 0.0, f"the coarse path, up to {p.max_coarse} waypoints")
        out = self.consult_map("coarse", lambda: coarse_messages(self.templates, gm, self.xy(self.start),
                                                                 self.xy(self.goal), self.G, p.max_coarse, self.grid,
                                                                 self.image()),
                               coarse_schema(gm.extent, p.max_coarse), coarse_rules(gm, self.start, p.max_coarse),
                               p.max_tokens_coarse)
        if out.value is None:
            raise SubtaskFailed("coarse", out.error)
        v, reach = out.value, component(gm, self.start)
        points, anchors = [], [self.start]
        for gp, why in v["points"]:
            entry = {"x": gp.x, "y": gp.y, "explanation": why, "status": gp.status, "moved_m": round(gp.moved_m, 4)}
            if gp.cell is not None and not reach[gp.cell[1], gp.cell[0]]:
                entry["status"] = "unreachable"
            if entry["status"] in ("ok", "moved"):
                entry["at"] = [round(c, 4) for c in self.xy(gp.cell)]
                anchors.append(gp.cell)
                self.repairs["snapped" if gp.status == "ok" else "moved"].append(entry)
            else:
                self.repairs["dropped"].append(entry)
            points.append(entry)
        for _ in range(len(v["points"]), v["given"]):
            self.repairs["dropped"].append({"x": None, "y": None, "status": f"malformed or beyond max_coarse "
                                                                              f"({p.max_coarse})"})
        self.anchors = anchors + [self.goal]
        pos = np.array([self.xy(a) for a in self.anchors])
        self.s = [0.0] + np.cumsum(np.hypot(*np.diff(pos, axis=0).T)).tolist()
        rt = route(gm, self.anchors)
        m = path_metrics(gm, rt.cells)
        self.coarse = {"strategy": v["strategy"], "reasoning": v["reasoning"], "waypoints": points,
                       "path": self.points(rt.cells), "length": round(m["length"], 4),
                       "avg_gain": round(m["avg_gain"], 4), "min_gain": round(m["min_gain"], 4), "raw": out.raw}
        self.coarse_route = rt
        self.emit("coarse", {"waypoints": self.points(self.anchors), **{
            k: self.coarse[k] for k in ("path", "length", "avg_gain", "min_gain", "strategy")},
            "explanations": [w["explanation"] for w in points]})

    # -- subtask 2 --------------------------------------------------------------------------------
    def run_focus(self):
        gm, p = self.gmap, self.p
        summary, radius = coarse_summary(gm, self.coarse_route.cells, self.anchors, self.G), self.area_radius()
        drawn = [list(p) for p in spine(gm, self.coarse_route.cells, MARKED_POINTS)]
        self.tell("focus", 0.5 if self.until == "focus" else 0.2, f"{p.n_areas} focus area{'s' * (p.n_areas != 1)} along the coarse path")
        out = self.consult_map("focus", lambda: focus_messages(self.templates, gm, self.xy(self.start),
                                                               self.xy(self.goal), self.G, p.n_areas, radius, summary,
                                                               self.grid, self.image(drawn)),
                               focus_schema(gm.extent, p.n_areas), focus_rules(gm, self.start, p.n_areas, radius),
                               p.max_tokens_focus)
        if out.value is None:
            raise SubtaskFailed("focus", out.error)
        polyline = np.array([self.xy(a) for a in self.anchors])
        areas = []
        for a in out.value["areas"]:
            s, d = along(polyline, a.x, a.y)
            areas.append(dataclasses.replace(a, s=s, direction=(float(d[0]), float(d[1]))))
        self.areas = sorted(areas, key=lambda a: (a.s, a.index))
        self.corridor = FocusCorridor(spine(gm, self.coarse_route.cells), p.max_distance)
        self.focus = {"strategy": out.value["strategy"], "reasoning": out.value["reasoning"],
                      "areas": [a.to_dict() for a in self.areas], "corridor": self.corridor.to_dict(),
                      "requested": p.n_areas, "radius": radius, "raw": out.raw}
        self.emit("focus", {"areas": self.focus["areas"], "strategy": self.focus["strategy"]})

    def image(self, path=None) -> bytes | None:
        """The heatmap for the next prompt (None in text mode): start and goal marked, `path` drawn."""
        if self.grid is not None or self.png is None:
            return None
        return self.png(path) if callable(self.png) else self.png

    def area_radius(self) -> float:
        """The areas' radius: `area_radius`, or (0, auto) enough for N discs to span the coarse path end
        to end, at least `max_distance`, and no more than `max_fine` picks can trace cell by cell (one
        every 1.5 waypoints across the disc): on a fine map the corridor and the coarse waypoints
        carry the route between areas."""
        if self.p.area_radius > 0:
            return self.p.area_radius
        d, trace = self.p.max_distance, 0.75 * self.p.max_fine * self.gmap.resolution
        return round(min(max(d, self.coarse["length"] / (2 * self.p.n_areas)), max(d, trace)), 3)

    def space(self) -> np.ndarray:
        """The focus search space: the areas, the corridor along the coarse route, start and goal."""
        mask = focus_mask(self.gmap, [FocusArea(a.x, a.y, a.radius) for a in self.areas] +
                          ([self.corridor] if self.corridor else [])) & self.gmap.free
        mask[self.start[1], self.start[0]] = mask[self.goal[1], self.goal[0]] = True
        return mask
