"""Evaluation scenarios: named start/goal pairs with a threshold G, read from a JSON file.

The shipped file (`common/data/scenarios.json`) holds the SCoTT paper's three scenarios on
the `lab` scene with the paper's published numbers for comparison; a user's own file in the
same format works everywhere the shipped one does:

    {"scene": "lab", "notes": "...", "paper_times_s": {"astar": 2.2, ...},
     "scenarios": [{"name": "path1", "title": "across the room", "start": [-2.5, -1.0],
                    "goal": [2.5, 4.5], "threshold": 0.7,
                    "paper": {"astar": {"length_m": 7.43, "avg_gain": 0.34}}, "note": "..."}]}

Only `scenarios` and, per scenario, `name`, `start`, `goal` and `threshold` are required;
an unknown field is an error (a typo must not silently drop a threshold).

>>> s = PAPER_SCENARIOS["path1"]
>>> s.start, s.goal, s.threshold, s.paper["dpwastar"].length_m
((-2.5, -1.0), (2.5, 4.5), 0.7, 9.15)
>>> [s.name for s in PAPER_SCENARIOS]
['path1', 'path2', 'path3']
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from types import MappingProxyType
from typing import Iterator, Mapping

from common.errors import InputError
from common.files import read_json_file

SCENARIOS_FILE = Path(__file__).parent / "data" / "scenarios.json"
_NAME = re.compile(r"[A-Za-z0-9_.-]+")  # names end up in file names and keys
_FIELDS = {"name", "title", "start", "goal", "threshold", "paper", "note"}
_TOP = {"scene", "source", "notes", "paper_times_s", "scenarios"}


@dataclasses.dataclass(frozen=True)
class PaperResult:
    """A number the paper published for one method on one scenario."""

    length_m: float | None = None
    avg_gain: float | None = None


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    start: tuple[float, float]          # metres
    goal: tuple[float, float]           # metres
    threshold: float                    # G: the average-gain threshold, normalized [0, 1]
    paper: Mapping[str, PaperResult] = dataclasses.field(default_factory=dict, hash=False)
    note: str = ""

    @property
    def label(self) -> str:
        """'path1 (across the room): G = 0.7' — a figure or table title.

        >>> PAPER_SCENARIOS[0].label
        'path1 (across the room): G = 0.7'
        """
        return f"{self.name}{f' ({self.title})' if self.title else ''}: G = {self.threshold:g}"


@dataclasses.dataclass(frozen=True)
class Scenarios:
    """A scenarios file: iterable and indexable (by position or name) like a tuple of Scenario."""

    scenarios: tuple[Scenario, ...]
    scene: str = "lab"
    notes: str = ""
    paper_times_s: Mapping[str, float] = dataclasses.field(default_factory=dict, hash=False)
    path: Path | None = None

    def __iter__(self) -> Iterator[Scenario]:
        return iter(self.scenarios)

    def __len__(self) -> int:
        return len(self.scenarios)

    def __getitem__(self, key: int | str) -> Scenario:
        if isinstance(key, str):
            for s in self.scenarios:
                if s.name == key:
                    return s
            raise InputError("unknown_scenario", f"no scenario named '{key}' "
                             f"(choose from {', '.join(s.name for s in self.scenarios)})")
        return self.scenarios[key]

    def check_on(self, gmap) -> "Scenarios":
        """Every start and goal on the map and free, or an InputError naming the scenario.

        >>> from common.dtmap import default_gainmap
        >>> len(PAPER_SCENARIOS.check_on(default_gainmap("lab")))
        3
        """
        for s in self.scenarios:
            for what, p in (("start", s.start), ("goal", s.goal)):
                try:
                    gmap.snap(*p, what=what)
                except InputError as e:
                    raise InputError(e.code, f"scenario '{s.name}': {e.message}") from None
        return self


def load_scenarios(path: str | Path | None = None) -> Scenarios:
    """The scenarios in `path` (default: the shipped paper scenarios), validated; a bundled set may
    be named instead of a file: `floor` is common/data/floor_scenarios.json.

    >>> load_scenarios().scene, len(load_scenarios()), load_scenarios("floor").scene
    ('lab', 3, 'floor')
    """
    if path is not None and _NAME.fullmatch(str(path)) and not Path(path).exists():
        bundled = SCENARIOS_FILE.with_name(f"{path}_scenarios.json")
        path = bundled if bundled.is_file() else path
    path = Path(path) if path is not None else SCENARIOS_FILE
    data = read_json_file(path, "bad_scenarios", "scenarios file")
    where = f"scenarios file '{path}'"
    if not isinstance(data, dict) or not isinstance(data.get("scenarios"), list) or not data["scenarios"]:
        raise InputError("bad_scenarios", f"{where} must be an object with a non-empty list 'scenarios'")
    _no_unknown(data, _TOP, where)
    scene = data.get("scene", "lab")
    notes = data.get("notes", "")
    if isinstance(notes, list) and all(isinstance(n, str) for n in notes):
        notes = "\n".join(notes)
    if not (isinstance(scene, str) and scene and isinstance(notes, str)):
        raise InputError("bad_scenarios", f"{where}: 'scene' must be a name and 'notes' text")
    times = data.get("paper_times_s", {})
    if not (isinstance(times, dict) and all(_number(v) and v >= 0 for v in times.values())):
        raise InputError("bad_scenarios", f"{where}: 'paper_times_s' must map methods to seconds")
    scenarios = tuple(_scenario(d, f"{where}, scenario {k + 1}") for k, d in enumerate(data["scenarios"]))
    names = [s.name for s in scenarios]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError("bad_scenarios", f"{where}: scenario names must be unique ({', '.join(twice)} repeats)")
    return Scenarios(scenarios, scene=scene, notes=notes, paper_times_s=MappingProxyType(dict(times)), path=path)


def _scenario(d, where: str) -> Scenario:
    if not isinstance(d, dict):
        raise InputError("bad_scenarios", f"{where} must be an object")
    name = d.get("name")
    if not (isinstance(name, str) and _NAME.fullmatch(name)):
        raise InputError("bad_scenarios", f"{where}: 'name' must be letters, digits, '_', '-' or '.', got {name!r}")
    where = f"{where} ('{name}')"
    _no_unknown(d, _FIELDS, where)
    for key in ("start", "goal", "threshold"):
        if key not in d:
            raise InputError("bad_scenarios", f"{where}: missing '{key}'")
    start, goal = (_point(d[k], f"{where}: '{k}'") for k in ("start", "goal"))
    G = d["threshold"]
    if not (_number(G) and 0.0 <= G <= 1.0):
        raise InputError("bad_scenarios", f"{where}: 'threshold' (G) must be a number in [0, 1], got {G!r}")
    title, note = d.get("title", ""), d.get("note", "")
    if not (isinstance(title, str) and isinstance(note, str)):
        raise InputError("bad_scenarios", f"{where}: 'title' and 'note' must be text")
    paper = d.get("paper", {})
    if not isinstance(paper, dict):
        raise InputError("bad_scenarios", f"{where}: 'paper' must map methods to results")
    return Scenario(name, title, start, goal, float(G),
                    MappingProxyType({m: _paper_result(r, f"{where}: paper '{m}'") for m, r in paper.items()}), note)


def _paper_result(r, where: str) -> PaperResult:
    if not isinstance(r, dict) or set(r) - {"length_m", "avg_gain"}:
        raise InputError("bad_scenarios", f"{where} must be {{\"length_m\": m, \"avg_gain\": g}}")
    length, gain = r.get("length_m"), r.get("avg_gain")
    if (length is not None and not (_number(length) and length > 0)) or \
            (gain is not None and not (_number(gain) and 0 <= gain <= 1)):
        raise InputError("bad_scenarios", f"{where}: length_m must be > 0 and avg_gain in [0, 1]")
    return PaperResult(length, gain)


def _point(p, where: str) -> tuple[float, float]:
    if not (isinstance(p, list) and len(p) == 2 and all(_number(v) for v in p)):
        raise InputError("bad_scenarios", f"{where} must be [x, y] in metres, got {p!r}")
    return float(p[0]), float(p[1])


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _no_unknown(d: dict, known: set, where: str) -> None:
    unknown = sorted(set(d) - known)
    if unknown:
        raise InputError("bad_scenarios", f"{where}: unknown field(s) {', '.join(map(repr, unknown))} "
                         f"(known: {', '.join(sorted(known))})")


def render_scenarios_figure(gmap, rows, out: str | Path, width: int = 640) -> Path:
    """One PNG at `out` with every scenario's map and paths in a grid, one legend (common.render.render_grid).

    rows: (Scenario, results) pairs, results being PlanResults or their dicts.

    >>> import tempfile, cv2
    >>> from common.dtmap import default_gainmap
    >>> from common.planners import PlanRequest, plan
    >>> gmap, s = default_gainmap("lab"), PAPER_SCENARIOS[2]
    >>> res = plan(gmap, "astar", PlanRequest(s.start, s.goal, s.threshold))
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     out = render_scenarios_figure(gmap, [(s, [res]), (s, [])], Path(folder) / "figs" / "cases.png")
    ...     out.name, cv2.imread(str(out)).shape[1]
    ('cases.png', 1280)
    """
    from common.render import overlays_from_results, render_grid, save_png

    if not rows:
        raise InputError("bad_scenarios", "no scenario to draw")
    image = render_grid(gmap, [{"paths": overlays_from_results([r if isinstance(r, dict) else r.to_dict()
                                                                 for r in results]),
                                "start": s.start, "goal": s.goal, "title": s.label} for s, results in rows],
                        width=width)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return save_png(image, out)


PAPER_SCENARIOS: Scenarios = load_scenarios()
"""The paper's three scenarios (the shipped file)."""
