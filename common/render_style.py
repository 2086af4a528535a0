"""How the heatmap looks: the gain palette, path colours and line styles, start/goal markers, text.

The normalized gain g(p) is drawn in 11 discrete colours (0.0 red ... 1.0 blue), obstacles white.
Paths and markers take colours off the gain palette, so they read on every cell.  Colours are BGR
(OpenCV's) except `LEVEL_RGB`; sizes are in pixels at an 800 px image, scaled by `size_factor`.

>>> LEVEL_BGR.shape, tuple(LEVEL_BGR[0]) == LEVEL_RGB[0][::-1]
((11, 3), True)
>>> size_factor(400), size_factor(1600), text_layout(2.0)
(0.75, 2.0, (0.9, 2, 40))
"""

from __future__ import annotations

import cv2
import numpy as np

# Gain level k (g = k/10) -> colour, RGB: red/orange (weak) through yellow and green to blue
# (strong).  Hue rises monotonically and no level comes near white, which means "obstacle".
LEVEL_RGB = (
    (165, 20, 10), (220, 55, 20), (240, 100, 30), (250, 150, 40), (253, 200, 50), (235, 230, 60),
    (170, 215, 70), (90, 180, 75), (30, 160, 120), (40, 130, 200), (35, 55, 150),
)
LEVEL_BGR = np.array([c[::-1] for c in LEVEL_RGB], np.uint8)
OBSTACLE_BGR = (255, 255, 255)
# Path colours (BGR) chosen off the gain palette: magenta, black, white, cyan, violet, pink, grey, brown.
PATH_BGR = ((255, 0, 255), (0, 0, 0), (255, 255, 255), (255, 255, 0),
            (211, 0, 148), (180, 105, 255), (128, 128, 128), (19, 69, 139))
# Path n's line: (width factor, dash length in px at 800 px; 0 solid).  Colour, dash and width all differ,
# and (paths 0-2, the usual A*, N-WA*, DP-WA*) each is narrower than the one before it, so paths that
# overlap still show each other: the wider one around the narrower, a dashed one's casing between its dashes.
PLAIN = (1.0, 0)  # a path given its colour but no style: one solid line (the VLM's coarse path, a drive's plan)
PATH_STYLE = ((3.0, 0), (1.7, 12), (0.7, 0), (1.7, 5), (1.2, 0), (0.7, 12), (1.2, 5), (0.7, 0))
# Start and goal markers (BGR), also off the gain palette: a magenta disc and a cyan diamond with a
# black outline and their letter, labelled "start" and "goal" beside them on the map.
START_BGR, GOAL_BGR, MARK_OUTLINE_BGR = (255, 0, 255), (255, 255, 0), (0, 0, 0)
MARKERS = {"start": (START_BGR, "S"), "goal": (GOAL_BGR, "G")}
MARKER_RADIUS = 11     # px at 800 px width: the disc's radius; the diamond's half-diagonal is 1.25 times it

FONT = cv2.FONT_HERSHEY_SIMPLEX
SHIFT = 4  # sub-pixel drawing: OpenCV coordinates in 1/16 px
INK = (40, 40, 40)


def size_factor(width: int) -> float:
    """Size of text and margins relative to an 800 px image; floored so small images stay legible."""
    return max(width, 600) / 800


def text_layout(k: float):
    """Font scale, thickness and row height at size factor k."""
    return 0.45 * k, max(1, round(k)), round(20 * k)
