"""SCoTT's subtask 3 and what follows it: each focus area refined to the model's waypoints, rounds that
re-ask the weakest area while the path misses G, and the gain-aware joins (`assembly.py`) when the path
through every choice still misses it.

`_Refinement` holds these steps of a run (`common/scott/pipeline.py`'s `_Run`, whose state they read and
write: the anchors, the areas in travel order, `refined`, `refine_log`, `g_rounds`, the joins); the path
through the choices is built here (`current`, `final`).  A subtask that ends the run raises
`SubtaskFailed`; what exists stays in the result.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from common.errors import InputError, ScottError
from common.planners.base import path_metrics
from common.scott.answers import refine_schema
from common.scott.areas import Area, choices
from common.scott.assembly import gain_joins
from common.scott.calls import RAW_ECHO
from common.scott.grounding import Route, route
from common.scott.subtasks import refine_messages, refine_rules

Cell = tuple[int, int]


class SubtaskFailed(Exception):
    """A subtask that ends the run: what exists stays in the result."""

    def __init__(self, subtask: str, error: ScottError, **where):
        super().__init__(error.message)
        self.subtask, self.error, self.where = subtask, error, where


class _Refinement:
    """Subtask 3 of a run, the G rounds and the joins (a mixin of the run's state, `pipeline._Run`)."""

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
                raise SubtaskFailed("refine", out.error, area=area.index)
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
                raise SubtaskFailed("refine", out.error, area=area.index)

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
