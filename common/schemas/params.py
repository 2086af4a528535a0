"""Selector parameters: the plan query's and the heatmap's, checked before any work starts.

Numbers must be finite; points and focus discs that a map is at hand for are checked against it
(`on_map`, `focus_on_map`), so no coordinate of 1e308 reaches a renderer or a search.
"""

from __future__ import annotations

import dataclasses
import math

from common import keys, methods
from common.errors import InputError
from common.focus import FocusArea
from common.gainmap import GainMap
from common.planners.base import PlanRequest
from common.schemas.messages import MAX_FOCUS_AREAS
from common.schemas.wire import FORMATS, shown

WAIT_DEFAULT_S = 5.0
WAIT_MAX_S = 8.0  # below Zenoh's 10 s default query timeout, so a waiting client never times out first
MAX_HEATMAP_JOBS = 8
MAX_HEATMAP_PATH = 64  # points of the heatmap's `path=` polyline (SCoTT's coarse path has far fewer)
HEATMAP_WIDTH = (200, 4000)  # px: what the renderer draws (common/render_frame.py takes its bounds from here)
MAX_TITLE = 200
PAGE_DEFAULT, PAGE_MAX = 20, 100  # rows of a job listing: by default, at most
REST_PARAMS = {"_raw"}  # the REST plugin forwards its own parameters with the selector


@dataclasses.dataclass(frozen=True)
class PlanQuery:
    method: str
    request: PlanRequest
    wait_s: float     # 0: reply with the job handle at once
    encoding: str
    map_version: str | None = None  # plan on this gain-map version (the one the caller saw), not the current


@dataclasses.dataclass(frozen=True)
class HeatmapQuery:
    width: int
    jobs: tuple[str, ...]
    start: tuple[float, float] | None
    goal: tuple[float, float] | None
    focus: tuple[FocusArea, ...]
    title: str
    path: tuple[tuple[float, float], ...] = ()  # a polyline drawn as SCoTT's coarse path (the VLM's image)


def reply_encoding(params: dict) -> str:
    name = params.get("encoding") or "msgpack"
    if name not in FORMATS:
        raise InputError("bad_param", f"encoding must be one of {', '.join(FORMATS)}, got {shown(name)}")
    return FORMATS[name]


def parse_plan_params(params: dict, default_method: str) -> PlanQuery:
    """`start=X,Y;goal=X,Y;threshold=G[;method=M][;focus=x,y,r|...][;surplus=S][;map=V][;wait=true|S][;encoding=json]`.

    `gain=G` is accepted for `threshold=G`; `surplus`: a trip's credit (PlanRequest.surplus); `map`: the gain-map
    version to plan on (a robot replanning on the map it was just told of).  Any other parameter is a method parameter (e.g.
    `lambda=0.2;eps=0.1` for nwastar), validated by the method registry (common/methods.py)."""
    params = dict(params)
    if "gain" in params and "threshold" not in params:
        params["threshold"] = params.pop("gain")
    for key in ("start", "goal", "threshold"):
        if not params.get(key):
            raise InputError("missing_param", f"parameter '{key}' is required "
                             f"(e.g. start=-2.5,-1;goal=2.5,4.5;threshold=0.7){_amp_hint(''.join(params.values()))}")
    known = {"start", "goal", "threshold", "method", "focus", "wait", "encoding", "surplus", "map"} | REST_PARAMS
    extra = {k: v for k, v in params.items() if k not in known}
    spec = methods.method(params.get("method") or default_method)
    typed = spec.to_wire(spec.parse(extra))  # refuses unknown parameters and bad values before a job exists
    extra = {k: typed[k] for k in extra}
    focus = parse_focus_param(params["focus"]) if params.get("focus") else None
    request = PlanRequest(start=parse_point(params["start"], "start"), goal=parse_point(params["goal"], "goal"),
                          threshold=_number(params["threshold"], "threshold"), focus=focus, params=extra,
                          surplus=_number(params["surplus"], "surplus") if params.get("surplus") else 0.0)
    method = spec.name
    return PlanQuery(method=method, request=request, wait_s=parse_wait(params.get("wait")),
                     encoding=reply_encoding(params), map_version=params.get("map") or None)


def parse_heatmap_params(params: dict) -> HeatmapQuery:
    """`[width=800][;job=<id>|<id>][;start=X,Y][;goal=X,Y][;path=x1,y1,x2,y2,...][;focus=x,y,r|...][;title=...]`.

    Points are checked here for form and finiteness; against the map by `on_map` and `path_on_map`.

    >>> parse_heatmap_params({"width": "4001"})
    Traceback (most recent call last):
    ...
    common.errors.InputError: width must be an integer in [200, 4000], got '4001'
    >>> parse_heatmap_params({"start": "-2.5,-1", "path": "-2.5,-1,0,4,2.5,4.5"}).path
    ((-2.5, -1.0), (0.0, 4.0), (2.5, 4.5))
    """
    known = {"width", "job", "start", "goal", "path", "focus", "title", "encoding"} | REST_PARAMS
    unknown = sorted(set(params) - known)
    if unknown:
        raise InputError("bad_param", f"unknown heatmap parameter(s) {shown(', '.join(unknown))} "
                         f"(known: {', '.join(sorted(known - REST_PARAMS))})")
    width, (lo, hi) = _number(params.get("width") or "800", "width"), HEATMAP_WIDTH
    if not (width == int(width) and lo <= width <= hi):
        raise InputError("bad_param", f"width must be an integer in [{lo}, {hi}], got {shown(params.get('width'))}")
    jobs = tuple(j for j in (params.get("job") or "").split("|") if j)
    if len(jobs) > MAX_HEATMAP_JOBS:  # each is fetched from the planner: keep the query well inside 10 s
        raise InputError("bad_param", f"at most {MAX_HEATMAP_JOBS} job ids per heatmap, got {len(jobs)}")
    title = params.get("title") or ""
    if len(title) > MAX_TITLE:
        raise InputError("bad_param", f"title must be at most {MAX_TITLE} characters, got {len(title):,}")
    return HeatmapQuery(width=int(width), jobs=jobs,
                        start=parse_point(params["start"], "start") if params.get("start") else None,
                        goal=parse_point(params["goal"], "goal") if params.get("goal") else None,
                        focus=parse_focus_param(params["focus"]) if params.get("focus") else (),
                        title=title, path=parse_path_param(params["path"]) if params.get("path") else ())


def parse_path_param(text: str, what: str = "path") -> tuple[tuple[float, float], ...]:
    """`x1,y1,x2,y2,...` in metres: one to MAX_HEATMAP_PATH points, every value finite.

    >>> parse_path_param("0,1, 2,3")
    ((0.0, 1.0), (2.0, 3.0))
    >>> parse_path_param("0,1,2")
    Traceback (most recent call last):
    ...
    common.errors.InputError: path must be x1,y1,x2,y2,... in metres (an even count of numbers), got 3 numbers
    """
    items = text.replace(" ", "").split(",")
    if len(items) > 2 * MAX_HEATMAP_PATH:  # before any parsing: a long selector costs no more than this
        raise InputError("bad_param", f"{what} must have at most {MAX_HEATMAP_PATH} points, "
                         f"got {(len(items) + 1) // 2:,}")
    try:
        values = [float(v) for v in items]
    except ValueError:
        raise InputError("bad_param", f"{what} must be x1,y1,x2,y2,... in metres, got {shown(text)}"
                         f"{_amp_hint(text)}") from None
    if len(values) % 2:
        raise InputError("bad_param", f"{what} must be x1,y1,x2,y2,... in metres (an even count of numbers), "
                         f"got {len(values)} numbers")
    bad = next((n for n, v in enumerate(values) if not math.isfinite(v)), None)
    if bad is not None:
        raise InputError("bad_param", f"{what} point {bad // 2} must be finite, got {shown(text)}")
    return tuple(zip(values[::2], values[1::2]))


def path_on_map(gmap: GainMap, path, what: str = "path") -> None:
    """InputError `off_map` unless every point of the polyline lies on the map, naming the first that does not.

    >>> import numpy as np
    >>> path_on_map(GainMap(1.0, (0.0, 0.0), np.ones((3, 4))), ((0, 0), (9, 1)))
    Traceback (most recent call last):
    ...
    common.errors.InputError: path point 1 (9, 1) is off the map (x in [-0.5, 3.5], y in [-0.5, 2.5])
    """
    for n, p in enumerate(path or ()):
        on_map(gmap, p, f"{what} point {n}")


def parse_point(text: str, what: str = "point") -> tuple[float, float]:
    """'X,Y' in metres, as selectors and the CLI take it (negatives and spaces included).

    >>> parse_point("-2.5, -1")
    (-2.5, -1.0)
    """
    try:
        x, y = (float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise InputError("bad_param", f"{what} must be X,Y in metres, got {shown(text)}{_amp_hint(text)}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError("bad_param", f"{what} must be finite, got {shown(text)}")
    return x, y


def parse_focus_param(text: str) -> tuple[FocusArea, ...]:
    """`x,y,r|x,y,r` ('|' is Zenoh's separator of several values of one parameter), at most MAX_FOCUS_AREAS.

    >>> parse_focus_param("0,1,0.5|1,2,1")
    (FocusArea(x=0.0, y=1.0, radius=0.5), FocusArea(x=1.0, y=2.0, radius=1.0))
    """
    items = text.split("|")
    if len(items) > MAX_FOCUS_AREAS:
        raise InputError("bad_focus", f"at most {MAX_FOCUS_AREAS} focus areas, got {len(items):,}")
    areas = []
    for k, item in enumerate(items):
        try:
            x, y, r = (float(v) for v in item.split(","))
        except ValueError:
            raise InputError("bad_focus", f"focus area {k} must be x,y,r (areas separated by '|'), "
                             f"got {shown(item)}{_amp_hint(item)}") from None
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(r) and r > 0):
            raise InputError("bad_focus", f"focus area {k} needs a finite centre and a positive radius")
        areas.append(FocusArea(x, y, r))
    return tuple(areas)


def on_map(gmap: GainMap, p: tuple[float, float] | None, what: str) -> None:
    """InputError `off_map` unless the point lies on the map (its cells' outer edges, as `GainMap.snap`).

    >>> import numpy as np
    >>> on_map(GainMap(1.0, (0.0, 0.0), np.ones((3, 4))), (1e308, 0), "start")
    Traceback (most recent call last):
    ...
    common.errors.InputError: start (1e+308, 0) is off the map (x in [-0.5, 3.5], y in [-0.5, 2.5])
    """
    if p is None:
        return
    xmin, xmax, ymin, ymax = _bounds(gmap)
    if not (xmin <= p[0] <= xmax and ymin <= p[1] <= ymax):
        raise InputError("off_map", f"{what} ({p[0]:g}, {p[1]:g}) is off the map "
                         f"(x in [{xmin:g}, {xmax:g}], y in [{ymin:g}, {ymax:g}])")


def focus_on_map(gmap: GainMap, areas) -> None:
    """InputError `bad_focus` unless every disc is centred on the map (every point of a corridor's line
    on it) with a radius at most its diagonal.

    >>> import numpy as np
    >>> focus_on_map(GainMap(1.0, (0.0, 0.0), np.ones((3, 4))), [FocusArea(1, 1, 1e308)])
    Traceback (most recent call last):
    ...
    common.errors.InputError: focus area 0: radius 1e+308 m is more than the map's diagonal (5 m)
    >>> from common.focus import FocusCorridor
    >>> focus_on_map(GainMap(1.0, (0.0, 0.0), np.ones((3, 4))), [FocusCorridor(((0, 0), (9, 1)), 0.5)])
    Traceback (most recent call last):
    ...
    common.errors.InputError: focus area 0: point (9, 1) is off the map (x in [-0.5, 3.5], y in [-0.5, 2.5])
    """
    xmin, xmax, ymin, ymax = _bounds(gmap)
    diagonal = math.hypot(xmax - xmin, ymax - ymin)
    for k, a in enumerate(areas or ()):
        line = getattr(a, "points", None)  # a corridor (FocusCorridor): every point of its line
        for x, y in line or [(a.x, a.y)]:
            if not (xmin <= x <= xmax and ymin <= y <= ymax):
                raise InputError("bad_focus", f"focus area {k}: {'point' if line else 'centre'} ({x:g}, {y:g}) is "
                                 f"off the map (x in [{xmin:g}, {xmax:g}], y in [{ymin:g}, {ymax:g}])")
        if not 0 < a.radius <= diagonal:
            raise InputError("bad_focus", f"focus area {k}: radius {a.radius:g} m is more than the map's "
                             f"diagonal ({diagonal:.2g} m)")


def _bounds(gmap: GainMap) -> tuple[float, float, float, float]:
    return tuple(float(v) for v in gmap.extent)


def parse_page_params(params: dict) -> tuple[int, str | None]:
    """(limit, after) of a job listing: `limit=N` rows (1-100, default 20), `after=<id>` the last job
    of the page before (None: the first page).

    >>> parse_page_params({}), parse_page_params({"limit": "5", "after": "ab12"})
    ((20, None), (5, 'ab12'))
    >>> parse_page_params({"limit": "500"})
    Traceback (most recent call last):
    ...
    common.errors.InputError: limit must be a whole number of rows in [1, 100], got '500'
    """
    text = params.get("limit")
    limit = PAGE_DEFAULT
    if text is not None:
        if not (text.isascii() and text.isdigit()) or not 1 <= int(text) <= PAGE_MAX:
            raise InputError("bad_param", f"limit must be a whole number of rows in [1, {PAGE_MAX}], got "
                             f"{shown(text)}{_amp_hint(text)}")
        limit = int(text)
    after = params.get("after")
    return limit, None if after is None else keys.chunk(after, "after (a job id)")


def parse_wait(text: str | None) -> float:
    if text is None or text in ("", "false", "0"):
        return 0.0
    if text == "true":
        return WAIT_DEFAULT_S
    seconds = _number(text, "wait")
    if not 0 <= seconds <= WAIT_MAX_S:
        raise InputError("bad_param", f"wait must be true, false or seconds in [0, {WAIT_MAX_S:g}]; "
                         "longer work is followed through the job keys")
    return seconds


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError("bad_param", f"{what} must be a number, got {shown(text)}{_amp_hint(str(text))}") from None
    if not math.isfinite(value):
        raise InputError("bad_param", f"{what} must be finite, got {shown(text)}")
    return value


def _amp_hint(text: str) -> str:
    # Zenoh separates selector parameters with ';' — with '&' the first value swallows the rest
    return " (separate selector parameters with ';', not '&')" if "&" in text else ""
