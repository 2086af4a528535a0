"""A gain map as ROS `map_server` files, and back.

`export(gmap, "lab.yaml")` writes four files, one pixel per waypoint cell (pixel row 0 = the top,
the highest y), origin = the lower-left cell's corner (common/ros/convert.py):

- `lab.yaml` + `lab.pgm`: the obstacle layer, `mode: trinary` (0 = obstacle, 254 = free), what Nav2's
  map_server, `scott-dt map import --occupancy` and `common.importers.load_occupancy` read;
- `lab_gain.yaml` + `lab_gain.pgm`: the gain layer, `mode: raw` (pixel = round(100 g), 255 = obstacle),
  which map_server loads as an OccupancyGrid of 0..100 = gain and -1 for obstacles.

`load(yaml)` reads both back into a GainMap with the same waypoints and gain levels (the dB values
and the normalization do not travel).  Rotated maps (origin yaw != 0) are refused, as by the importer.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from common.errors import InputError
from common.files import read_text_file
from common.mapfiles import image_size
from common.gainmap import GainMap
from common.importers import load_occupancy
from common.ros.convert import centre_origin, corner_origin

FREE_PIXEL, OCCUPIED_PIXEL, NO_GAIN_PIXEL = 254, 0, 255
THRESHOLDS = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}


def gain_yaml(yaml_path: str | Path) -> Path:
    """Where the gain layer of an exported map lives: `<stem>_gain.yaml` next to it.

    >>> gain_yaml("out/lab.yaml").as_posix()
    'out/lab_gain.yaml'
    """
    p = Path(yaml_path)
    return p.with_name(f"{p.stem}_gain.yaml")


def _write_layer(yaml_path: Path, pixels: np.ndarray, mode: str, resolution: float, corner) -> None:
    image = yaml_path.with_suffix(".pgm")
    if not cv2.imwrite(str(image), np.flipud(pixels).astype(np.uint8)):
        raise InputError("bad_output", f"cannot write '{image}'")
    meta = {"image": image.name, "mode": mode, "resolution": float(resolution),
            "origin": [float(corner[0]), float(corner[1]), 0.0], **THRESHOLDS}
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))


def export(gmap: GainMap, yaml_path: str | Path) -> list[Path]:
    """Write the map_server files of `gmap`; returns the four paths (yaml, pgm, gain yaml, gain pgm)."""
    yaml_path = Path(yaml_path)
    if yaml_path.suffix != ".yaml":
        raise InputError("bad_output", f"output '{yaml_path}' must end in .yaml")
    if not yaml_path.parent.is_dir():
        raise InputError("bad_output", f"output folder '{yaml_path.parent}' does not exist")
    corner = corner_origin(gmap.origin, gmap.resolution)
    obstacles = np.where(gmap.free, FREE_PIXEL, OCCUPIED_PIXEL)
    gains = np.where(gmap.free, np.round(np.nan_to_num(gmap.gain) * 100), NO_GAIN_PIXEL)
    _write_layer(yaml_path, obstacles, "trinary", gmap.resolution, corner)
    _write_layer(gain_yaml(yaml_path), gains, "raw", gmap.resolution, corner)
    return [yaml_path, yaml_path.with_suffix(".pgm"), gain_yaml(yaml_path), gain_yaml(yaml_path).with_suffix(".pgm")]


def _raw_layer(yaml_path: Path, shape, resolution: float, corner) -> np.ndarray:
    """A `mode: raw` layer's pixel values, rows bottom-up, checked to cover the same cells."""
    meta = yaml.safe_load(read_text_file(yaml_path, "bad_occupancy", "gain layer"))
    if not isinstance(meta, dict) or meta.get("mode") != "raw" or "image" not in meta:
        raise InputError("bad_occupancy", f"'{yaml_path}' is not a `mode: raw` map_server gain layer")
    try:
        same = (np.isclose(float(meta["resolution"]), resolution) and
                np.allclose([float(v) for v in meta["origin"][:2]], corner) and abs(float(meta["origin"][2])) < 1e-6)
    except (KeyError, TypeError, ValueError, IndexError):
        same = False
    image_path = yaml_path.parent / str(meta["image"])
    image_size(image_path, "bad_occupancy", "gain layer image")  # refuses a decompression bomb unread
    image = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    if not same or image is None or image.shape != tuple(shape):
        raise InputError("misaligned", f"the gain layer '{yaml_path}' does not cover the obstacle layer's cells")
    return image[::-1].astype(int)


def load(yaml_path: str | Path, name: str = "") -> GainMap:
    """The GainMap of exported map_server files: obstacles from `yaml_path`, gains from its `_gain` layer
    (every free cell g = 1 when there is none, as for any plain occupancy map)."""
    yaml_path = Path(yaml_path)
    blocked, r, corner = load_occupancy(yaml_path)
    gain = np.ones(blocked.shape)
    free = ~blocked
    if gain_yaml(yaml_path).is_file():
        raw = _raw_layer(gain_yaml(yaml_path), blocked.shape, r, corner)
        free &= raw <= 100
        gain = raw / 100.0
    if not free.any():
        raise InputError("bad_occupancy", f"'{yaml_path}' has no free cell")
    return GainMap(resolution=r, origin=centre_origin(corner, r), gain=np.where(free, gain, np.nan),
                   name=name or yaml_path.stem)
