import cv2
import numpy as np
import pytest

from common.errors import InputError
from common.focus import FocusArea
from common.gainmap import GainMap
from common.render import PathOverlay, encode_png, overlays_from_results, render_heatmap, save_png
from common.render_frame import heatmap_frame
from common.render_style import LEVEL_BGR, PATH_BGR

WHITE = (255, 255, 255)


def ramp_map(ny=3) -> GainMap:
    """Gain rising 0.0 .. 1.0 along x (11 columns), one obstacle cell in the middle row."""
    g = np.tile(np.arange(11) / 10, (ny, 1))
    g[1, 4] = np.nan
    return GainMap(0.5, (-1.0, 2.0), g)


def random_map(seed=0, shape=(17, 23)) -> GainMap:
    rng = np.random.default_rng(seed)
    g = rng.integers(0, 11, shape) / 10
    g[rng.random(shape) < 0.15] = np.nan
    return GainMap(0.11, (-3.5, -2.0), g)


def pixel(img, frame, x, y):
    u, v = frame.world_to_pixel(x, y)
    return tuple(int(c) for c in img[int(round(float(v))), int(round(float(u)))])


def cell_block(img, frame, gmap, i, j, frac=0.35):
    """The pixels within frac of a cell size around cell (i, j)'s centre."""
    u, v = frame.world_to_pixel(*gmap.position(i, j))
    h = max(1, int(frac * frame.px_per_m * gmap.resolution))
    u, v = int(round(float(u))), int(round(float(v)))
    return img[v - h:v + h + 1, u - h:u + h + 1].reshape(-1, 3)


@pytest.mark.parametrize("width", [200, 333, 800, 1600, 4000])
@pytest.mark.parametrize("axes,legend", [(True, True), (False, False), (True, False)])
def test_image_size_follows_width_and_frame(width, axes, legend):
    gmap = random_map()
    img = render_heatmap(gmap, width=width, axes=axes, legend=legend, title="t")
    f = heatmap_frame(gmap, width, axes=axes, legend=legend)
    assert img.dtype == np.uint8 and img.shape == (f.height, width, 3)
    assert 0 <= f.left and f.left + f.plot_width <= width and f.top + f.plot_height <= f.height


@pytest.mark.parametrize("width", [199, 4001, 0, -5, 800.0, True, "800", None])
def test_bad_width(width):
    with pytest.raises(InputError) as e:
        render_heatmap(ramp_map(), width=width)
    assert e.value.code == "bad_render"


def test_obstacle_cells_are_white():
    gmap = random_map()
    for axes in (False, True):
        img = render_heatmap(gmap, axes=axes, legend=False)
        f = heatmap_frame(gmap, axes=axes, legend=False)
        for j, i in zip(*np.nonzero(~gmap.free)):
            block = cell_block(img, f, gmap, i, j)
            white = (block == WHITE).all(axis=1)
            # without axes every pixel; with axes all but the darkened grid lines
            assert white.all() if not axes else white.mean() > 0.6


def test_each_cell_shows_its_level_colour_where_the_frame_puts_it():
    gmap = random_map(seed=3)
    img = render_heatmap(gmap, width=900, axes=False, legend=False)
    f = heatmap_frame(gmap, 900, axes=False, legend=False)
    table = np.vstack([LEVEL_BGR, WHITE])
    ny, nx = gmap.shape
    for j in range(ny):
        for i in range(nx):
            assert pixel(img, f, *gmap.position(i, j)) == tuple(table[gmap.level[j, i]])


def test_y_axis_points_up():
    g = np.zeros((4, 4))
    g[-1] = 1.0  # the top row (largest y) is the strongest
    gmap = GainMap(1.0, (0.0, 0.0), g)
    img = render_heatmap(gmap, axes=False, legend=False)
    f = heatmap_frame(gmap, axes=False, legend=False)
    assert tuple(img[f.top + 2, f.left + 2]) == tuple(LEVEL_BGR[10])
    assert tuple(img[f.top + f.plot_height - 3, f.left + 2]) == tuple(LEVEL_BGR[0])


def test_colour_order_follows_gain():
    gmap = ramp_map()
    img = render_heatmap(gmap, legend=False)
    f = heatmap_frame(gmap, legend=False)
    # median over each cell, so a grid line through a centre cannot decide
    colours = np.array([np.median(cell_block(img, f, gmap, i, 0), axis=0) for i in range(11)], np.uint8)
    assert (colours == LEVEL_BGR).all()
    hue = cv2.cvtColor(colours[None], cv2.COLOR_BGR2HSV)[0, :, 0].astype(int)
    assert hue[0] < 15 and hue[-1] > 100  # red/orange at 0.0, blue at 1.0 (OpenCV hue: 0..180)
    assert (np.diff(hue) > 0).all()


def test_levels_are_distinguishable_and_unlike_obstacles():
    lab = cv2.cvtColor(np.vstack([LEVEL_BGR, WHITE]).astype(np.uint8)[None], cv2.COLOR_BGR2LAB)[0].astype(float)
    d = np.linalg.norm(lab[:, None] - lab[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d[:11, :11].min() > 20 and d[11, :11].min() > 40


def test_path_and_markers_change_pixels_along_the_path_only():
    gmap = ramp_map(ny=5)
    base = render_heatmap(gmap)
    a, b = (-0.5, 2.5), (3.5, 3.5)
    img = render_heatmap(gmap, paths=[PathOverlay([a, b], "A*")], start=a, goal=b)
    f = heatmap_frame(gmap)
    for t in np.linspace(0, 1, 25):
        p = np.add(a, t * np.subtract(b, a))
        assert pixel(img, f, *p) != pixel(base, f, *p)
    assert pixel(img, f, 3.5, 2.0) == pixel(base, f, 3.5, 2.0)  # a cell far from the path
    assert pixel(img, f, *a) != pixel(base, f, *a)


def test_paths_get_distinct_colours_and_legend_entries():
    gmap = ramp_map(ny=5)
    paths = [PathOverlay([(-1, 2 + k), (4, 2 + k)], f"p{k}") for k in range(3)]
    img = render_heatmap(gmap, paths=paths, legend=False)
    f = heatmap_frame(gmap, legend=False)
    assert [pixel(img, f, 1.5, 2 + k) for k in range(3)] == list(PATH_BGR[:3])
    assert (render_heatmap(gmap, paths=paths) != render_heatmap(gmap, paths=[
        PathOverlay(p.points, "") for p in paths])).any()  # labels appear in the legend


def test_focus_area_is_an_outline_that_keeps_the_colours():
    gmap = ramp_map(ny=7)
    base = render_heatmap(gmap, axes=False)
    img = render_heatmap(gmap, axes=False, focus=[FocusArea(0.5, 3.5, 0.8)])
    f = heatmap_frame(gmap, axes=False)
    for x, y in ((0.5, 3.5), (0.2, 3.2), (0.9, 3.7)):  # inside the disc: the gain colour itself, untinted
        assert pixel(img, f, x, y) == pixel(base, f, x, y)
    assert pixel(img, f, 0.5 + 0.8, 3.5) == (0, 0, 0)  # the outline
    assert pixel(img, f, 3.5, 3.5) == pixel(base, f, 3.5, 3.5)


def test_overlapping_paths_stay_distinct():
    """N-WA* (black, dashed) and DP-WA* (white, thinner) on the same pixels: both remain visible."""
    gmap = GainMap(0.1, (0.0, 0.0), np.full((40, 60), 0.5))
    line = [[0.5, 2.0], [5.5, 2.0]]
    results = [{"method": "astar", "path": None}, {"method": "nwastar", "path": line},
               {"method": "dpwastar", "path": line}]
    f = heatmap_frame(gmap, axes=False, legend=False)
    u0, u1 = (int(round(float(f.world_to_pixel(x, 0)[0]))) for x in (1.0, 5.0))
    v = int(round(float(f.world_to_pixel(0, 2.0)[1])))

    def along(n, dv=0):
        img = render_heatmap(gmap, paths=overlays_from_results(n), axes=False, legend=False)
        return (img[v + dv, u0:u1] < 60).all(-1), (img[v + dv, u0:u1] > 150).all(-1)  # dark, light
    black, white = along(results)
    assert white.all()                                   # DP-WA*'s white core on top, the whole way
    black_edge, white_edge = along(results, 3)
    assert black_edge.sum() > 20 and white_edge.sum() > 20  # beside it N-WA*'s dashes and its casing between
    nw_black, nw_white = along(results[:2])
    assert nw_black.sum() > 20 and nw_white.sum() > 20      # N-WA* alone: black dashes, white core between


def test_legend_gives_length_gain_and_fallback():
    gmap = ramp_map(ny=20)
    results = [{"method": "scott-dpwastar", "path": [[0, 3], [3, 3]], "length": 3.0, "avg_gain": 0.55,
                "fallback": True}]
    o = overlays_from_results(results)
    assert o[0].note.splitlines() == ["fallback: DP-WA*'s", "3.00 m, gain 0.55"]
    with_note = render_heatmap(gmap, paths=o)
    without = render_heatmap(gmap, paths=[PathOverlay(o[0].points, o[0].label, o[0].color)])
    f = heatmap_frame(gmap)
    legend = np.s_[:, f.left + f.plot_width + 1:]
    # the notes add two lines of ink under the label in the legend column
    ink = lambda im: ((im[legend] < 128).all(-1)).any(1)
    assert ink(with_note).sum() > ink(without).sum() + 10


def test_round_trip_pixel_world():
    rng = np.random.default_rng(1)
    for gmap in (ramp_map(), random_map(), GainMap(0.25, (10.0, -7.0), np.ones((40, 2)))):
        for width, axes, legend in ((800, True, True), (217, False, False), (3000, True, False)):
            f = heatmap_frame(gmap, width, axes=axes, legend=legend)
            xmin, xmax, ymin, ymax = gmap.extent
            x, y = rng.uniform(xmin, xmax, 100), rng.uniform(ymin, ymax, 100)
            u, v = f.world_to_pixel(x, y)
            assert np.allclose(f.pixel_to_world(u, v), (x, y), atol=1e-9)
            assert np.allclose(f.world_to_pixel(xmin, ymax), (f.left - 0.5, f.top - 0.5))
            assert np.allclose(f.world_to_pixel(xmax, ymin), (f.left + f.plot_width - 0.5,
                                                              f.top + f.plot_height - 0.5), atol=0.51)


def test_png_round_trip(tmp_path):
    img = render_heatmap(random_map(), paths=[PathOverlay([(-3, -1.5), (-1.5, -0.5)], "x")])
    decoded = cv2.imdecode(np.frombuffer(encode_png(img), np.uint8), cv2.IMREAD_COLOR)
    assert (decoded == img).all()
    path = save_png(img, tmp_path / "h.png")
    assert (cv2.imread(str(path)) == img).all() and [p.name for p in tmp_path.iterdir()] == ["h.png"]


def test_overlays_from_results():
    results = [{"method": "astar", "path": [[0, 0], [1, 1]]}, {"method": "nwastar", "path": None},
               {"method": "dpwastar", "path": [[0, 0], [1, 0], [1, 1]]}]
    o = overlays_from_results(results)
    assert [x.label for x in o] == ["astar", "dpwastar"]
    assert [x.color for x in o] == [PATH_BGR[0], PATH_BGR[2]]  # colours keep the results' positions
    render_heatmap(ramp_map(), paths=o)


@pytest.mark.parametrize("kwargs", [
    {"paths": [PathOverlay([], "empty")]},
    {"paths": [PathOverlay([[0, 0], [1]], "ragged")]},
    {"paths": [PathOverlay([[0, 0], [np.nan, 1]], "nan")]},
    {"paths": [PathOverlay([[0, 0]], "c", color=(0, 0, 300))]},
    {"paths": [PathOverlay([[0, 0]], "c", color="red")]},
    {"paths": [PathOverlay(None, "none")]},
    {"start": (1,)},
    {"goal": ("a", 1)},
    {"start": (np.inf, 0)},
])
def test_bad_overlays(kwargs):
    with pytest.raises(InputError) as e:
        render_heatmap(ramp_map(), **kwargs)
    assert e.value.code == "bad_render"


@pytest.mark.parametrize("focus", [[{"center": [0, 0], "radius": 1}], [FocusArea(0, 0, 0)], [FocusArea(0, np.nan, 1)]])
def test_bad_focus(focus):
    with pytest.raises(InputError) as e:
        render_heatmap(ramp_map(), focus=focus)
    assert e.value.code == "bad_render"
