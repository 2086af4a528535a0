"""plan_scott / run_scott: SCoTT's three strategic chain-of-thought subtasks, grounded in the DT, with honest accounting.

The model is injected: `ask(messages, schema, *, max_tokens, temperature) -> Answer`.  The run
never raises for a misbehaving model: a failed subtask ends it with what exists (no path, the
coarse path, or a path with some areas unrefined) and says why; bad input raises InputError and
`should_stop()` -> Cancelled.  A repaired path is never reported as the model's own: `model_route`
is true only when nothing beyond snapping to the grid and straight (or equally short) joins was done.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Callable

import numpy as np

from common.errors import InputError, ScottError
from common.gainmap import GainMap
from common.planners.base import PlanRequest, path_metrics
from common.scott.answers import coarse_schema, focus_schema, refine_schema
from common.focus import FocusArea, FocusCorridor, focus_mask
from common.scott.areas import Area, along, choices, component, spine
from common.scott.assembly import gain_joins
from common.scott.calls import Ledger, RAW_ECHO
from common.scott.grounding import Route, route
from common.scott.params import ScottParams
from common.scott.prompts import load_templates
from common.scott.report import ScottResult, build_result, path_progress
from common.scott.subtasks import (coarse_messages, coarse_rules, coarse_summary, focus_messages, focus_rules,
                                   refine_messages, refine_rules)
from common.scott.textgrid import text_grid

Cell = tuple[int, int]
MARKED_POINTS = 64  # most vertices of the coarse path drawn on subtask 2's image (the heatmap query's bound)


class _Failed(Exception):
    """A subtask that ends the run: what exists stays in the result."""

    def __init__(self, subtask: str, error: ScottError, **where):
        super().__init__(error.message)
        self.subtask, self.error, self.where = subtask, error, where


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
class _Run:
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
        except _Failed as f:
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
            raise _Failed("coarse", out.error)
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
            raise _Failed("focus", out.error)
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

    # -- subtask 3 --------------------------------------------------------------------------------
    def sequence(self, refined: dict, leave_out: Area | None = None) -> list[list[Cell]]:
        """The choices in travel order, as blocks: the coarse waypoints, each refined area's chain in
        the place of the coarse waypoints inside its disc (or, where none lies inside, in the gap
        where it adds the least length), and for `leave_out` an empty block where its chain will go."""
        blocks: list[list[Cell]] = [[c] for c in self.anchors[1:-1]]
        coarse = [True] * len(blocks)
        for a in self.areas:
            if a.index not in refined and a is not leave_out:
                continue
            chain = [] if a is leave_out else list(refined[a.index])
            inside = [k for k, b in enumerate(blocks) if coarse[k] and a.contains(self.gmap, b[0])]
            at = inside[0] if inside else self._cheapest_gap(blocks, chain or [self.nearest_free(a)])
            for k in reversed(inside):
                del blocks[k], coarse[k]
            blocks.insert(at, chain)
            coarse.insert(at, False)
        return blocks

    def nearest_free(self, area: Area) -> Cell:
        return min(area.cells, key=lambda c: math.hypot(*(np.subtract(self.xy(c), (area.x, area.y)))))

    def _cheapest_gap(self, blocks: list[list[Cell]], chain: list[Cell]) -> int:
        """Where in `blocks` (an index to insert at) the chain adds the least straight-line length."""
        ends = [[self.start]] + [b for b in blocks if b] + [[self.goal]]
        pos = [k for k, b in enumerate(blocks) if b]   # block index of each non-empty block
        first, last = np.array(self.xy(chain[0])), np.array(self.xy(chain[-1]))

        def cost(g):  # between ends[g] and ends[g + 1]
            p, q = np.array(self.xy(ends[g][-1])), np.array(self.xy(ends[g + 1][0]))
            return np.hypot(*(first - p)) + np.hypot(*(q - last)) - np.hypot(*(q - p))
        g = min(range(len(ends) - 1), key=cost)
        return 0 if g == 0 else pos[g - 1] + 1

    def current(self, refined: dict) -> Route:
        """The path through every choice in travel order (a choice made twice, as where two areas
        overlap, counts once: at its first place)."""
        chain = [c for cells in self.sequence(refined) for c in cells]
        anchors = (self.start, *dict.fromkeys(c for c in chain if c not in (self.start, self.goal)), self.goal)
        if anchors not in self.routes:  # a refinement asks for the same route two or three times
            self.routes[anchors] = route(self.gmap, list(anchors))
        return self.routes[anchors]

    def status(self, area: Area) -> tuple:
        seq = self.sequence(self.refined, leave_out=area)
        slot = next(k for k, cells in enumerate(seq) if not cells)
        before = [cells[-1] for cells in seq[:slot] if cells]
        after = [cells[0] for cells in seq[slot + 1:] if cells]
        rt = self.current(self.refined)
        m = path_metrics(self.gmap, rt.cells)
        inside = [self.gmap.level[j, i] / 10 for i, j in rt.cells if area.contains(self.gmap, (i, j))]
        here = f"; inside this area it averages {np.mean(inside):.2f} over {len(inside)} waypoints" if inside else ""
        text = (f"The current path ({len(self.refined)} of {len(self.areas)} areas refined) is {m['length']:.2f} m "
                f"long and averages {m['avg_gain']:.3f}{here}.")
        return self.xy(before[-1] if before else self.start), self.xy(after[0] if after else self.goal), text

    @staticmethod
    def stub(order: int, area: Area, error=None) -> dict:
        """The start of an area's refinement record (all a skipped area gets)."""
        return {"area": area.index, "order": order, "center": [round(area.x, 4), round(area.y, 4)],
                "skipped": error is not None, "adopted": False, "error": error}

    def ask_area(self, order: int, area: Area, extra: list | None = None, label: str = ""):
        gm, p = self.gmap, self.p
        if label:  # a G round: after every area's first answer
            self.tell("refine", 0.85, f"{label}, area {order} of {len(self.areas)} again (the path misses G)")
        else:
            self.tell("refine", 0.35 + 0.5 * (order - 1) / len(self.areas), f"area {order} of {len(self.areas)}")
        ids, level = choices(gm, area, p.max_choices, self.current(self.refined).cells or [])
        entry, exit_, status = self.status(area)
        msgs = refine_messages(self.templates, gm, self.xy(self.start), self.xy(self.goal), self.G, area, order,
                               len(self.areas), ids, level, entry, exit_, status, p.max_fine) + (extra or [])
        out = self.consult("refine", msgs, refine_schema(list(ids), p.max_fine), refine_rules(ids, p.max_fine),
                           p.max_tokens_refine, area=area.index, label=label)
        log = {**self.stub(order, area), "choices": len(ids), "thinning": level, "label": label,
               "problems": out.problems, "strategy": "", "reasoning": [], "waypoints": [], "raw": out.raw}
        if out.value is not None:
            log.update(strategy=out.value["strategy"], reasoning=out.value["reasoning"], waypoints=[
                {"id": name, "x": round(self.xy(c)[0], 4), "y": round(self.xy(c)[1], 4),
                 "gain": float(gm.gain[c[1], c[0]]), "explanation": why} for name, c, why in out.value["chosen"]])
        if out.error is not None:
            log["error"] = out.error.to_dict()
        cells = [c for _, c, _ in out.value["chosen"]] if out.value is not None else None
        return cells, log, out

    def run_refine(self):
        for order, area in enumerate(self.areas, start=1):
            cells, log, out = self.ask_area(order, area)
            log["adopted"] = cells is not None
            self.refine_log.append(log)
            if cells is not None:
                self.refined[area.index] = cells
            if out.error is not None and not isinstance(out.error, InputError):
                for later, rest in enumerate(self.areas[order:], start=order + 1):   # the model is gone or slow
                    self.refine_log.append(self.stub(later, rest, out.error.to_dict()))
                raise _Failed("refine", out.error, area=area.index)
            if out.error is not None:
                self.errors.append({"subtask": "refine", "area": area.index, **out.error.to_dict()})

    def meet_g(self):
        """While the path misses G, re-ask the weakest untried area with the specific shortfall."""
        tried = set()
        before = self.current(self.refined).cells
        for _ in range(self.p.max_rounds):
            rt = self.current(self.refined)
            avg = path_metrics(self.gmap, rt.cells)["avg_gain"]
            if avg >= self.G - 1e-9:
                return
            weak = []
            for order, a in enumerate(self.areas, start=1):
                inside = [self.gmap.level[j, i] for i, j in rt.cells if a.contains(self.gmap, (i, j))]
                if a.index not in tried and inside:
                    weak.append((float(np.mean(inside)) / 10, order, a, len(inside)))
            if not weak:
                return
            mean, order, area, n = min(weak, key=lambda t: t[:2])
            tried.add(area.index)
            last = next((log for log in reversed(self.refine_log) if log["area"] == area.index), {})
            say = (f"The whole path averages {avg:.3f}, below G = {self.G:g}. Its {n} waypoints inside this area "
                   f"average {mean:.2f}. Choose waypoints with higher gain, even if the path gets a little longer.")
            chosen = [w["id"] for w in last.get("waypoints", [])]
            echo = json.dumps({"waypoints": chosen}) if chosen else (last.get("raw") or "(no usable answer)")[:RAW_ECHO]
            extra = [{"role": "assistant", "content": echo}, {"role": "user", "content": say}]
            cells, log, out = self.ask_area(order, area, extra, label="G round")
            after = None
            if cells is not None:
                trial = {**self.refined, area.index: cells}
                after = path_metrics(self.gmap, self.current(trial).cells)["avg_gain"]
                log["adopted"] = after > avg + 1e-9
                if log["adopted"]:
                    self.refined = trial
                    self.pre_g = before
            else:
                log["adopted"] = False
            self.refine_log.append(log)
            self.g_rounds.append({"area": area.index, "before": round(avg, 4),
                                  "after": None if after is None else round(after, 4), "adopted": log["adopted"]})
            if out.error is not None and not isinstance(out.error, InputError):
                raise _Failed("refine", out.error, area=area.index)

    def join_for_g(self):
        """When the path through every choice still misses G: one gain-aware join (`assembly.py`)."""
        rt = self.current(self.refined)
        if rt.cells is None or not self.areas:
            return
        chosen = {c for cells in self.sequence(self.refined) for c in cells}
        self.tell("join", 0.95, "gain-aware joins between the chosen waypoints (no model call)")
        cells, self.joins = gain_joins(self.gmap, rt.cells, chosen, self.G, self.space(), self.ledger.should_stop)
        self.joined = cells if self.joins else None

    def final(self) -> Route:
        """The path the run ends with: through every choice, re-joined for G where that was needed."""
        rt = self.current(self.refined)
        return rt if self.joined is None else dataclasses.replace(rt, cells=self.joined)
