"""The image the VLM sees: start, goal and the coarse path drawn on the heatmap (common/render.py),
the heatmap query's start/goal/path parameters, and a reference site's vision
(benchmarks/reference/vision.py) finding the marks from the pixels where the request put them."""

import threading
from collections import OrderedDict
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from benchmarks.reference.vision import find_marks, plot_box
from common import schemas
from common.dtmap import default_gainmap
from common.errors import InputError
from common.focus import FocusArea
from common.render import render_heatmap
from common.render_frame import heatmap_frame
from common.render_style import GOAL_BGR, LEVEL_BGR, START_BGR
from common.vlm_image import COARSE_BGR, _crop, focus_crop_png, vlm_heatmap_png
from common.schemas.params import MAX_HEATMAP_PATH, parse_path_param, path_on_map

MAPS = {name: default_gainmap(name) for name in ("lab", "floor")}


def decode(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


def tolerance(gmap, width=800) -> float:
    """One map cell plus one pixel's worth of metres."""
    return gmap.resolution + 1 / heatmap_frame(gmap, width).px_per_m


def positions(gmap, n=6, seed=0):
    """Start/goal pairs: the map's opposite corners, edge midpoints, and seeded random points on it
    at least 3 marker sizes apart."""
    xmin, xmax, ymin, ymax = gmap.extent
    pairs = [((xmin, ymax), (xmax, ymin)), ((xmax, ymax), (xmin, ymin)),
             ((xmin, (ymin + ymax) / 2), ((xmin + xmax) / 2, ymax))]
    rng = np.random.default_rng(seed)
    min_m = 60 / heatmap_frame(gmap).px_per_m
    while len(pairs) < n + 3:
        s, g = (rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)), (rng.uniform(xmin, xmax), rng.uniform(ymin, ymax))
        if np.hypot(s[0] - g[0], s[1] - g[1]) >= min_m:
            pairs.append((s, g))
    return pairs


def polyline_distance(p, poly) -> float:
    poly = np.asarray(poly, float)
    a, ab = poly[:-1], np.diff(poly, axis=0)
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def hausdorff(a, b, step=0.02) -> float:
    def dense(poly):
        poly = np.asarray(poly, float)
        out = [poly[:1]]
        for p, q in zip(poly[:-1], poly[1:]):
            n = max(1, int(np.hypot(*(q - p)) / step))
            out.append(p + (q - p) * (np.arange(1, n + 1) / n)[:, None])
        return np.vstack(out)
    return max(max(polyline_distance(p, b) for p in dense(a)), max(polyline_distance(p, a) for p in dense(b)))


# -- the reference site's vision -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["lab", "floor"])
def test_find_marks_finds_start_and_goal_where_the_request_put_them(name):
    gmap = MAPS[name]
    f, tol = heatmap_frame(gmap, 800), tolerance(gmap)
    for start, goal in positions(gmap):
        marks = find_marks(vlm_heatmap_png(gmap, 800, start=start, goal=goal), gmap.extent)
        assert marks["box"] == (f.left, f.top, f.plot_width, f.plot_height)
        assert np.hypot(*np.subtract(marks["start"], start)) <= tol, (start, marks["start"])
        assert np.hypot(*np.subtract(marks["goal"], goal)) <= tol, (goal, marks["goal"])
        assert marks["path"] is None


@pytest.mark.parametrize("width", [600, 1200])
def test_find_marks_at_other_widths(width):
    gmap = MAPS["lab"]
    for start, goal in positions(gmap, n=2, seed=width):
        marks = find_marks(vlm_heatmap_png(gmap, width, start=start, goal=goal), gmap.extent)
        assert np.hypot(*np.subtract(marks["start"], start)) <= tolerance(gmap, width)
        assert np.hypot(*np.subtract(marks["goal"], goal)) <= tolerance(gmap, width)


def coarse_paths(gmap, n=4, seed=1):
    """Coarse-path-like polylines: monotone in x (no crossings), no corner sharper than 40 degrees."""
    xmin, xmax, ymin, ymax = gmap.extent
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        k = int(rng.integers(2, 8))
        xs = xmin + (xmax - xmin) * (np.arange(k) + rng.uniform(0.1, 0.9, k)) / k
        pts = np.stack([xs, rng.uniform(ymin, ymax, k)], -1)
        v1, v2 = pts[:-2] - pts[1:-1], pts[2:] - pts[1:-1]
        angles = np.degrees(np.arccos(np.clip((v1 * v2).sum(1) / np.hypot(*v1.T) / np.hypot(*v2.T), -1, 1)))
        if (angles >= 40).all():
            out.append([tuple(p) for p in (pts if len(out) % 2 else pts[::-1])])
    return out


@pytest.mark.parametrize("name", ["lab", "floor"])
def test_find_marks_reads_the_coarse_path(name):
    gmap = MAPS[name]
    tol = tolerance(gmap)
    for path in coarse_paths(gmap):
        marks = find_marks(vlm_heatmap_png(gmap, 800, start=path[0], goal=path[-1], path=path), gmap.extent)
        assert np.hypot(*np.subtract(marks["start"], path[0])) <= tol
        assert np.hypot(*np.subtract(marks["goal"], path[-1])) <= tol
        assert hausdorff(marks["path"], path) <= tol, (path, marks["path"])
        assert np.hypot(*np.subtract(marks["path"][0], path[0])) <= tol  # in travel order


@pytest.mark.parametrize("name", ["lab", "floor"])
def test_a_heatmap_without_marks_has_none(name):
    gmap = MAPS[name]
    marks = find_marks(vlm_heatmap_png(gmap, 800), gmap.extent)
    assert (marks["start"], marks["goal"], marks["path"]) == (None, None, None)
    only_start = find_marks(vlm_heatmap_png(gmap, 800, start=positions(gmap)[4][0]), gmap.extent)
    assert only_start["start"] is not None and only_start["goal"] is None and only_start["path"] is None


def test_find_marks_refuses_what_is_no_heatmap():
    with pytest.raises(ValueError, match="decodable"):
        find_marks(b"not a png", MAPS["lab"].extent)
    blank = cv2.imencode(".png", np.full((300, 400, 3), 255, np.uint8))[1].tobytes()
    with pytest.raises(ValueError, match="frame"):
        find_marks(blank, MAPS["lab"].extent)
    with pytest.raises(ValueError, match="extent"):
        find_marks(vlm_heatmap_png(MAPS["lab"]), (1, 0, 0, 1))


# -- what the image shows --------------------------------------------------------------------------

def test_marks_are_off_the_gain_palette_and_tell_apart():
    lab = cv2.cvtColor(np.array([LEVEL_BGR.tolist() + [START_BGR, GOAL_BGR, COARSE_BGR]], np.uint8),
                       cv2.COLOR_BGR2LAB)[0].astype(float)
    d = np.linalg.norm(lab[:, None] - lab[None], axis=-1)
    assert d[11:, :11].min() > 40  # each mark far from every gain colour
    assert d[11, 12] > 40 and d[11, 13] > 40 and d[12, 13] > 40  # and from each other


def test_start_is_a_disc_and_goal_a_diamond():
    gmap = MAPS["lab"]
    img = decode(vlm_heatmap_png(gmap, 800, start=(-2.5, -1.0), goal=(2.5, 4.5)))
    left, top, w, h = plot_box(img)
    plot = img[top:top + h, left:left + w]
    shapes = {}
    for kind, colour in (("start", START_BGR), ("goal", GOAL_BGR)):
        mask = (np.abs(plot.astype(int) - colour).max(axis=2) < 60).astype(np.uint8)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(contours, key=cv2.contourArea)
        x, y, bw, bh = cv2.boundingRect(c)
        shapes[kind] = cv2.contourArea(c) / (bw * bh)  # a disc fills pi/4 of its box, a diamond half
        assert bw >= 15 and bh >= 15  # the fill alone, inside its outline: over 20 px across at 800 px
    assert abs(shapes["start"] - np.pi / 4) < 0.08 and abs(shapes["goal"] - 0.5) < 0.08, shapes


def test_the_vlm_image_keeps_colour_bar_and_axes_and_marks_only_near_them():
    gmap = MAPS["lab"]
    start, goal, path = (-2.5, -1.0), (2.5, 4.5), [(-2.5, -1.0), (-2.2, 3.5), (2.5, 4.5)]
    bare = render_heatmap(gmap, width=800)
    img = decode(vlm_heatmap_png(gmap, 800, start=start, goal=goal, path=path))
    f = heatmap_frame(gmap, 800)
    assert img.shape == bare.shape
    below = slice(f.top + f.plot_height + 1, None)  # the x axis, its ticks and labels
    assert (img[below] == bare[below]).all()
    assert (img[:, :f.left - 1] == bare[:, :f.left - 1]).all()  # the y axis
    bar = img[f.top:f.top + 300, f.left + f.plot_width + 1:]
    for colour in LEVEL_BGR:  # every level's swatch in the colour bar
        assert (bar == colour).all(axis=2).sum() > 100
    # inside the plot only the marks changed pixels: far from them the heatmap is untouched
    changed = (img != bare).any(axis=2)[f.top:f.top + f.plot_height, f.left:f.left + f.plot_width]
    v, u = np.nonzero(changed)
    x, y = f.pixel_to_world(u + f.left, v + f.top)
    near = np.array([polyline_distance(p, path) for p in np.stack([x, y], -1)[::7]])
    assert near.max() * f.px_per_m < 60  # labels sit beside the markers


def test_render_heatmap_draws_the_same_marks():
    gmap = MAPS["lab"]
    png = vlm_heatmap_png(gmap, 800, start=(0.0, 0.0), goal=(1.0, 2.0))
    assert (decode(png) == render_heatmap(gmap, width=800, start=(0.0, 0.0), goal=(1.0, 2.0))).all()


def test_focus_crop_shows_the_areas_cells_in_the_heatmaps_colours():
    gmap, area = MAPS["lab"], FocusArea(-2.2, 1.5, 1.0)
    img = decode(focus_crop_png(gmap, area, 400, start=(-2.5, -1.0), goal=(2.5, 4.5),
                                path=[(-2.5, -1.0), (-2.2, 3.5), (2.5, 4.5)]))
    sub = _crop(gmap, area.x - area.radius, area.x + area.radius, area.y - area.radius, area.y + area.radius)
    xmin, xmax, ymin, ymax = sub.extent
    assert xmin <= area.x - area.radius + gmap.resolution and xmax >= area.x + area.radius - gmap.resolution
    f = heatmap_frame(sub, 400)
    assert plot_box(img) == (f.left, f.top, f.plot_width, f.plot_height)
    table = np.vstack([LEVEL_BGR, [255, 255, 255]])
    ny, nx = sub.shape
    agree = []
    for j in range(0, ny, 3):
        for i in range(0, nx, 3):
            u, v = (int(round(float(c))) for c in f.world_to_pixel(*sub.position(i, j)))
            agree.append(tuple(img[v, u]) == tuple(table[sub.level[j, i]]))
    assert np.mean(agree) > 0.8  # all but the cells under the path and the grid lines
    with pytest.raises(InputError):
        focus_crop_png(gmap, FocusArea(0, 0, -1))


# -- the heatmap query -----------------------------------------------------------------------------

def test_heatmap_params_take_start_goal_and_path():
    q = schemas.parse_heatmap_params({"width": "800", "start": "-2.5,-1", "goal": "2.5,4.5",
                                      "path": "-2.5,-1, -2.2,3.5, 2.5,4.5"})
    assert (q.start, q.goal, q.path) == ((-2.5, -1.0), (2.5, 4.5), ((-2.5, -1.0), (-2.2, 3.5), (2.5, 4.5)))
    bare = schemas.parse_heatmap_params({"width": "800", "start": "-2.5,-1", "goal": "2.5,4.5"})
    assert bare.path == () and hash(bare) != hash(q) and bare != q  # the service's cache tells them apart
    assert schemas.parse_heatmap_params({}).path == ()


@pytest.mark.parametrize("params,code,text", [
    ({"start": "1"}, "bad_param", "start must be X,Y"),
    ({"goal": "a,b"}, "bad_param", "goal must be X,Y"),
    ({"start": "inf,0"}, "bad_param", "start must be finite"),
    ({"goal": "1e999,0"}, "bad_param", "goal must be finite"),
    ({"path": "0,1,2"}, "bad_param", "path must be x1,y1,x2,y2"),
    ({"path": "0,1,x,2"}, "bad_param", "path must be x1,y1,x2,y2"),
    ({"path": "0,1,2,nan"}, "bad_param", "path point 1 must be finite"),
    ({"path": ",".join(["1"] * (2 * MAX_HEATMAP_PATH + 2))}, "bad_param", f"at most {MAX_HEATMAP_PATH} points"),
    ({"path": "0,1&goal=2,3"}, "bad_param", "separate selector parameters with ';'"),
    ({"paths": "0,1,2,3"}, "bad_param", "unknown heatmap parameter"),
])
def test_heatmap_params_refuse_bad_points_naming_them(params, code, text):
    with pytest.raises(InputError) as e:
        schemas.parse_heatmap_params(params)
    assert e.value.code == code and text in e.value.message, e.value.message


def test_path_of_64_points_is_taken():
    text = ",".join(f"{k * 0.05:.2f},0" for k in range(MAX_HEATMAP_PATH))
    assert len(parse_path_param(text)) == MAX_HEATMAP_PATH


def test_points_off_the_map_are_refused_naming_them():
    gmap = MAPS["lab"]
    path_on_map(gmap, ((-2.5, -1.0), (2.5, 4.5)))
    with pytest.raises(InputError) as e:
        path_on_map(gmap, ((-2.5, -1.0), (2.5, 4.5), (9.0, 0.0)))
    assert e.value.code == "off_map" and e.value.message.startswith("path point 2 (9, 0) is off the map")
    with pytest.raises(InputError) as e:
        schemas.on_map(gmap, (0.0, -30.0), "goal")
    assert e.value.code == "off_map" and "goal" in e.value.message


# -- the heatmap service's handler, without the network ------------------------------------------------

def handler():
    """HeatmapService.render on a stand-in for the service (its map, cache and key), no Zenoh."""
    from services.heatmap.__main__ import HeatmapService

    gmap = MAPS["lab"]

    def no_jobs(job_id, timeout):
        raise AssertionError("no job was named")
    state = SimpleNamespace(cache=OrderedDict(), lock=threading.Lock(), stats={"rendered": 0, "cache_hits": 0},
                            maps=SimpleNamespace(current=lambda: gmap), key="dt/lab/heatmap", job_result=no_jobs)
    return state, (lambda params: HeatmapService.render(state, None, params))


def test_the_service_answers_the_vlm_image_and_caches_it_by_its_marks():
    state, render = handler()
    gmap = MAPS["lab"]
    params = {"width": "800", "start": "-2.5,-1", "goal": "2.5,4.5", "path": "-2.5,-1,-2.2,3.5,2.5,4.5"}
    reply = render(params)
    assert reply.encoding == schemas.PNG
    assert reply.payload == vlm_heatmap_png(gmap, 800, start=(-2.5, -1), goal=(2.5, 4.5),
                                            path=[(-2.5, -1), (-2.2, 3.5), (2.5, 4.5)])
    assert render(params).payload == reply.payload and state.stats == {"rendered": 1, "cache_hits": 1}
    without = render({"width": "800", "start": "-2.5,-1", "goal": "2.5,4.5"})
    assert without.payload != reply.payload and state.stats["rendered"] == 2
    assert without.payload == vlm_heatmap_png(gmap, 800, start=(-2.5, -1), goal=(2.5, 4.5))
    assert render({"width": "800"}).payload == vlm_heatmap_png(gmap, 800)  # a bare query, as before


@pytest.mark.parametrize("params,code,text", [
    ({"path": "-2.5,-1,9,0"}, "off_map", "path point 1 (9, 0) is off the map"),
    ({"start": "-2.5,-30"}, "off_map", "start (-2.5, -30) is off the map"),
    ({"path": "0,1,2"}, "bad_param", "path must be"),
])
def test_the_service_refuses_bad_marks_before_drawing(params, code, text):
    state, render = handler()
    with pytest.raises(InputError) as e:
        render(params)
    assert e.value.code == code and text in e.value.message
    assert state.stats["rendered"] == 0 and not state.cache
