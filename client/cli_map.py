"""`scott-dt map ...`: compute a scene's gain map, render it, import one from outside, export it.

    scott-dt map compute --scene lab [--backend sionna|model] [--samples N] [--resolution R] --out lab.json
    scott-dt map render lab.json --out lab.png [--path result.json ...] [--focus FOCUS.json]
    scott-dt map import points.json [--scene lab | --resolution R] [--occupancy map.yaml] --out map.json
    scott-dt map import lab.yaml --out map.json          # an exported ROS map: both layers back
    scott-dt map export lab --format ros --out lab.yaml  # map_server YAML + PGM, and the gain layer
    scott-dt map uncertainty --out std.png               # the running twin's calibrated map: its std per cell
    scott-dt map reset                                   # the twin forgets its measurements: the prior again
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from client.cli import add_connect_flags, load_map_arg, parse_point
from common.errors import InputError
from common.propagation import BACKENDS

EXPORT_FORMATS = ("ros",)
# common.importers.METHODS and common.propagation.sionna_rt.DEFAULT_SAMPLES, here so that the parser is
# built without numpy, scipy and OpenCV (tests/test_cold_start.py checks that they agree)
IMPORT_METHODS = ("nearest", "linear")
DEFAULT_SAMPLES = 100_000_000


def register(subparsers) -> None:
    p = subparsers.add_parser("map", help="compute, render or import a gain map")
    sub = p.add_subparsers(dest="map_command", required=True)

    c = sub.add_parser("compute", help="ray-trace (or model) a scene's gain map")
    c.add_argument("--scene", default="lab", help="bundled scene name or scene .json (default: lab)")
    c.add_argument("--backend", choices=BACKENDS, default=None,
                   help="sionna (ray tracing) or model (multi-wall); default: sionna when installed")
    c.add_argument("--resolution", type=float, help="waypoint spacing [m] (default: the scene's)")
    c.add_argument("--samples", type=int, help=f"rays per access point (sionna; default {DEFAULT_SAMPLES}, "
                                                "the shipped lab map's: ~70 s on 2 cores)")
    c.add_argument("--cache-dir", help="map cache (default: $SCOTT_DT_CACHE or ~/.cache/scott-dt)")
    c.add_argument("--out", required=True, help="map file to write (.json or .npz)")
    c.set_defaults(func=cmd_compute)

    r = sub.add_parser("render", help="draw a gain map as a PNG heatmap")
    r.add_argument("map", help="map file (.json/.npz) or a bundled scene name for its shipped map")
    r.add_argument("--out", required=True, help="PNG to write")
    r.add_argument("--path", action="append", default=[], metavar="RESULT.json",
                   help="`scott-dt solve --json` output to overlay (repeatable)")
    r.add_argument("--focus", metavar="FOCUS.json", help="focus areas to shade")
    r.add_argument("--start", type=parse_point, help="start marker X,Y (default: the first path's start)")
    r.add_argument("--goal", type=parse_point, help="goal marker X,Y (default: the first path's end)")
    r.add_argument("--width", type=int, default=800, help="image width in pixels")
    r.add_argument("--title", help="title above the map")
    r.set_defaults(func=cmd_render)

    i = sub.add_parser("import", help="a gain map from path-gain points, a Sionna radio map or a ROS map")
    i.add_argument("source", help="points (.json/.csv), Sionna radio map (.npz), gain map (.json/.npz), "
                                  "or a ROS map that `map export` wrote (.yaml)")
    i.add_argument("--occupancy", metavar="MAP.yaml", help="ROS map_server map as the obstacle layer")
    i.add_argument("--scene", help="resample points onto this scene's waypoint grid and obstacles")
    i.add_argument("--resolution", type=float, help="waypoint spacing [m] for points (default: their spacing)")
    i.add_argument("--method", choices=IMPORT_METHODS, default="nearest", help="point resampling")
    i.add_argument("--name", default="", help="map name (default: the source file's stem)")
    i.add_argument("--out", required=True, help="map file to write (.json or .npz)")
    i.set_defaults(func=cmd_import)

    e = sub.add_parser("export", help="write a gain map as ROS map_server files (obstacles and gain layers)")
    e.add_argument("map", help="map file (.json/.npz) or a bundled scene name for its shipped map")
    e.add_argument("--format", choices=EXPORT_FORMATS, default="ros", help="ros: map_server YAML + PGM")
    e.add_argument("--out", required=True, metavar="FILE.yaml",
                   help="the obstacle layer's YAML; FILE.pgm, FILE_gain.yaml and FILE_gain.pgm are written beside it")
    e.set_defaults(func=cmd_export)

    u = sub.add_parser("uncertainty", help="draw the running twin's calibrated map's posterior std as a PNG")
    u.add_argument("--out", required=True, help="PNG to write")
    u.add_argument("--width", type=int, default=800, help="image width in pixels")
    u.add_argument("--scene", default=os.environ.get("SCOTT_DT_SCENE", "lab"))
    add_connect_flags(u)
    u.set_defaults(func=cmd_uncertainty)

    z = sub.add_parser("reset", help="make the running twin forget its measurements (the map is the prior again)")
    z.add_argument("--scene", default=os.environ.get("SCOTT_DT_SCENE", "lab"))
    z.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the prior map (default 10)")
    add_connect_flags(z)
    z.set_defaults(func=cmd_reset)


def _console():
    from rich.console import Console

    return Console(stderr=True)


def cmd_compute(args) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from common import dtmap
    from common.scenes import load_scene

    scene = load_scene(args.scene)
    if args.resolution is not None:
        scene = scene.with_resolution(args.resolution)
    backend = args.backend or ("sionna" if _sionna_available() else "model")
    out = _out_path(args.out, (".json", ".npz"))
    console = _console()
    t0 = time.perf_counter()
    gmap = dtmap.cached_gainmap(scene, backend, samples=args.samples, cache_dir=args.cache_dir)
    cached = gmap is not None
    if not cached:
        with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                      console=console, transient=True) as bar:
            task = bar.add_task(f"{scene.name}: {backend}", total=1.0)
            gmap = dtmap.gainmap_for_scene(scene, backend, samples=args.samples, cache_dir=args.cache_dir,
                                           progress=lambda done, text: bar.update(task, completed=done,
                                                                                  description=text))
    gmap.save(out)
    n = gmap.normalization
    how = (f"cached, {dtmap.cache_path(scene, backend, args.samples, args.cache_dir)}" if cached
           else f"{time.perf_counter() - t0:.1f} s")
    console.print(f"{out}: {scene.name} via {describe_source(gmap.source)}, {gmap.shape[1]}x{gmap.shape[0]} "
                  f"waypoints, {gmap.n_free} free, g = 0..1 over {n['db_min']:.1f}..{n['db_max']:.1f} dB ({how})",
                  soft_wrap=True)
    return 0


def describe_source(source: dict | None) -> str:
    """A map's provenance in a few words.

    >>> describe_source({"backend": "sionna", "samples": 100000000, "sionna_rt": "2.2.0"})
    'sionna (100,000,000 rays per access point, sionna-rt 2.2.0)'
    >>> describe_source({"backend": "model", "model": "multi-wall"}), describe_source(None)
    ('model (multi-wall)', 'unknown source')
    """
    if not source:
        return "unknown source"
    if source.get("backend") == "sionna":
        return f"sionna ({source.get('samples', 0):,} rays per access point, sionna-rt {source.get('sionna_rt', '?')})"
    return f"{source.get('backend', '?')} ({source.get('model', '')})" if source.get("model") else \
        str(source.get("backend", "?"))


def cmd_render(args) -> int:
    from common.focus import load_focus
    from common.render import overlays_from_results, render_heatmap, save_png

    gmap = load_map_arg(args.map)
    results = [r for path in args.path for r in _load_results(path)]
    overlays = overlays_from_results(results)
    focus = load_focus(args.focus) if args.focus else []
    start, goal = args.start, args.goal
    if overlays:
        first = overlays[0].points
        start = start or tuple(first[0])
        goal = goal or tuple(first[-1])
    out = _out_path(args.out, (".png",))
    img = render_heatmap(gmap, width=args.width, paths=overlays, focus=focus, start=start, goal=goal,
                         title=args.title)
    save_png(img, out)
    _console().print(f"{out}: {img.shape[1]}x{img.shape[0]} px, {len(overlays)} path(s)", soft_wrap=True)
    return 0


def cmd_import(args) -> int:
    from common.importers import import_gainmap
    from common.scenes import load_scene

    scene = load_scene(args.scene) if args.scene else None
    out = _out_path(args.out, (".json", ".npz"))
    if Path(args.source).suffix == ".yaml":  # a map `map export --format ros` wrote: both layers back
        from common.ros import mapserver

        if args.occupancy or scene is not None or args.resolution is not None:
            raise InputError("bad_import", f"'{args.source}' is a whole ROS map: --occupancy, --scene and "
                             "--resolution do not apply")
        gmap = mapserver.load(args.source, name=args.name)
    else:
        gmap = import_gainmap(args.source, occupancy=args.occupancy, resolution=args.resolution,
                              method=args.method, scene=scene, name=args.name)
    gmap.save(out)
    _console().print(f"{out}: {gmap.shape[1]}x{gmap.shape[0]} waypoints at {gmap.resolution:g} m, "
                               f"{gmap.n_free} free", soft_wrap=True)
    return 0


def cmd_export(args) -> int:
    from common.ros import mapserver

    gmap = load_map_arg(args.map)
    paths = mapserver.export(gmap, _out_path(args.out, (".yaml",)))
    _console().print(f"{', '.join(str(p) for p in paths)}: {gmap.shape[1]}x{gmap.shape[0]} cells at "
                               f"{gmap.resolution:g} m, {gmap.n_free} free, origin (cell corner) "
                               f"{gmap.origin[0] - gmap.resolution / 2:g}, {gmap.origin[1] - gmap.resolution / 2:g}",
                               soft_wrap=True)
    return 0


def cmd_uncertainty(args) -> int:
    """`get dt/<scene>/gainmap?uncertainty` drawn by common/twin/figure.py over the current map's geometry."""
    import numpy as np

    from client.zenoh_client import Client
    from common import keys, schemas
    from common.render import save_png
    from common.twin.calibrate import uncertainty_from_msg
    from common.twin.figure import render_uncertainty

    out = _out_path(args.out, (".png",))
    with Client(args.connect, config=args.config) as client:
        unc = uncertainty_from_msg(client.get_one(f"{keys.gainmap(args.scene)}?uncertainty"))
        gmap = schemas.gainmap_from_msg(client.get_one(keys.gainmap(args.scene)))
    std = np.asarray(unc["std_db"], float)
    source = unc.get("source") or {}
    what = (f"calibrated from {source['calibrated_from']:,} measurements in {unc['cells']:,} cells"
            if source.get("calibrated_from") else "the prior (no measurements)")
    img = render_uncertainty(gmap, std, width=args.width, title=f"posterior std: {what}")
    save_png(img, out)
    finite = std[np.isfinite(std)]
    _console().print(f"{out}: map {unc['version']}, {what}; std {finite.min():.2f}..{finite.max():.2f} dB "
                     f"(median {np.median(finite):.2f})", soft_wrap=True)
    return 0


def cmd_reset(args) -> int:
    """The calibration_reset put on dt/<scene>/config, then the map followed until it is the prior again."""
    from client.zenoh_client import Client
    from common import keys, schemas
    from common.errors import Timeout
    from common.twin.calibrate import reset_msg
    from transport.session import put_msg

    with Client(args.connect, config=args.config) as client:
        put_msg(client.session, keys.scene_config(args.scene), reset_msg())
        deadline = time.monotonic() + args.wait
        while True:
            gmap = schemas.gainmap_from_msg(client.get_one(keys.gainmap(args.scene)))
            if not (gmap.source or {}).get("calibrated_from"):
                break
            if time.monotonic() > deadline:
                raise Timeout("timeout", f"the gain map is still calibrated {args.wait:g} s after the reset "
                              f"(version {gmap.version}): is the gainmap service up?")
            time.sleep(0.2)
    _console().print(f"{args.scene}: the measurements are forgotten; the map is the prior again (version "
                     f"{gmap.version})", soft_wrap=True)
    return 0


def _sionna_available() -> bool:
    from common.propagation import sionna_rt
    return sionna_rt.available()


def _out_path(text: str, suffixes: tuple[str, ...]) -> Path:
    path = Path(text)
    if path.suffix not in suffixes:
        raise InputError("bad_output", f"output '{path}' must end in {' or '.join(suffixes)}")
    if not path.parent.is_dir():
        raise InputError("bad_output", f"output folder '{path.parent}' does not exist")
    return path


def _load_results(path: str) -> list[dict]:
    """Planner results from `scott-dt solve --json`: one object or a list of them."""
    from common.files import read_json_file

    data = read_json_file(path, "bad_result", "result file")
    results = data if isinstance(data, list) else [data]
    for r in results:
        path_ok = isinstance(r, dict) and "path" in r and (r["path"] is None or (
            isinstance(r["path"], list) and all(isinstance(p, list) and len(p) == 2 and
                                                all(isinstance(v, (int, float)) for v in p) for p in r["path"])))
        if not path_ok:
            raise InputError("bad_result", f"result file '{path}' must hold {{\"method\": ..., \"path\": [[x, y], ...]}}")
    return results
