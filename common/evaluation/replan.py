"""The ap-failure scenario (issue 22 §4), its pure parts: which access point serves a route, the truth that
switches it off, whether the trip can still meet G after it, and the figure.

The scene is `lab-2ap` (common/scenes/lab-2ap.json: the lab and a second access point); the route DP-WA*'s
path1 on the twin's prior.  The access point that serves the route is the best server (max_k PG_k + P_k, the
model backend's per-AP maps) on most of its waypoints; it goes off at `AT_FRACTION` of the planned drive.
A seed draws the truth's shadowing field and its measurement noise.  Feasibility after the failure: DP-WA*
on the truth as it is after the failure (its levels under the prior's normalization), from the waypoint
where the robot was when the AP went off, with the trip's experienced surplus up to there (what the record's
measurements give): a trip that cannot meet G whatever it does from there is not counted against the goal.
The same search on the twin's best knowledge -- the prior with that access point off (common/twin/aps.py),
no shadowing -- says whether a twin that knows of the failure, and nothing else, could plan a rest at all.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from common.gainmap import GainMap
from common.planners import PlanRequest, plan
from common.propagation import multiwall
from common.robot.result import nearest_free
from common.scenes import Scene
from common.twin.aps import predicted_map
from common.twin.replan import passed, surplus
from common.twin.truth import RadioTruth, TruthParams

SCENE = "lab-2ap"
AT_FRACTION = 1 / 3
SHADOWING_DB, CORRELATION_M, NOISE_DB = 4.0, 1.0, 1.0


def serving_ap(scene: Scene, route) -> int:
    """The access point that is the best server on most of the route's waypoints (model backend).

    >>> from common.scenes import load_scene
    >>> serving_ap(load_scene("lab-2ap"), [[-2.5, 4.0], [-2.0, 4.5]])   # under ap0, top left
    0
    """
    per_ap = multiwall.path_gain_db(scene) + np.array([a.power_dbm for a in scene.access_points])[:, None, None]
    (x0, y0), _ = scene.grid()
    p = np.asarray(route, float)
    i = np.round((p[:, 0] - x0) / scene.resolution).astype(int)
    j = np.round((p[:, 1] - y0) / scene.resolution).astype(int)
    best = np.argmax(per_ap[:, j, i], axis=0)
    return int(np.bincount(best, minlength=len(scene.access_points)).argmax())


def failure_truth(ap: int, seed: int) -> dict:
    """The truth of one seed (TruthParams fields): shadowing, noise, and `ap` off at AT_FRACTION."""
    return TruthParams(shadowing_db=SHADOWING_DB, correlation_m=CORRELATION_M, noise_db=NOISE_DB, seed=seed,
                       events=[{"ap": ap, "kind": "off", "at_fraction": AT_FRACTION}]).to_dict()


def feasible_after(scene: Scene, prior: GainMap, truth: dict, at_s: float, measurements: dict, goal,
                   threshold: float) -> dict:
    """Whether the trip can still meet G after the failure at sim time `at_s`: DP-WA* on the truth then, from
    where the robot was, with the surplus of what it measured before (a drive record's `measurements`)."""
    events = [{**{k: v for k, v in e.items() if k != "at_fraction"}, "at_s": at_s} for e in truth["events"]]
    params = TruthParams.from_dict({**truth, "events": events})
    radio = RadioTruth(scene, prior, params)
    t = np.asarray(measurements["t"])
    upto = t <= at_s + 1e-9
    x, y, db = (np.asarray(measurements[k])[upto] for k in ("x", "y", "gain_db"))
    trip = passed(prior, x, y, db, radio.norm)
    here = prior.point(*trip.cells[-1])
    S = surplus(trip.levels, threshold)
    request = PlanRequest(here, tuple(goal), threshold, surplus=S, params={"time_limit": 60})
    res = plan(radio.truth_map(at_s), "dpwastar", request)
    on = [all(e["ap"] != k for e in events if e["kind"] == "off") for k in range(len(scene.access_points))]
    known = plan(predicted_map(scene, prior, on), "dpwastar", dataclasses.replace(request, params={"time_limit": 20}))
    return {"feasible": res.path is not None, "from": list(here), "surplus": S, "length": res.length,
            "reason": res.reason, "twin_feasible": known.path is not None, "twin_length": known.length,
            "twin_reason": known.reason}


def figure(prior: GainMap, calibrated: GainMap, drive: dict, path, title: str = ""):
    """The planned paths (the first and every replan's), the driven trajectory coloured by the experienced gain,
    over the calibrated map: an RGB image (matplotlib, Agg)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from common.twin.replan import levels_from_db
    fig, ax = plt.subplots(figsize=(6.4, 6.4), dpi=110)
    xmin, xmax, ymin, ymax = calibrated.extent
    im = ax.imshow(np.ma.masked_invalid(calibrated.gain), origin="lower", extent=(xmin, xmax, ymin, ymax),
                   cmap="Greys_r", vmin=0, vmax=1, alpha=0.8)
    fig.colorbar(im, ax=ax, fraction=0.04, label="calibrated map g")
    p = np.asarray(path)
    ax.plot(p[:, 0], p[:, 1], "--", color="tab:blue", lw=1.5, label="planned (start)")
    for k, r in enumerate(drive.get("replans") or []):
        if r.get("path") and r.get("adopted_t") is not None:
            q = np.asarray(r["path"])
            ax.plot(q[:, 0], q[:, 1], "-", color="tab:orange", lw=1.2, alpha=0.9,
                    label="replanned" if k == 0 else None)
    m = drive["measurements"]
    g = levels_from_db(m["gain_db"], prior.normalization) / 10
    sc = ax.scatter(m["x"], m["y"], c=g, s=6, cmap="viridis", vmin=0, vmax=1, zorder=3)
    fig.colorbar(sc, ax=ax, fraction=0.04, label="experienced g (measured)")
    for a in prior.access_points:
        ax.plot(*a["position"][:2], "r^", ms=8)
    ax.set_xlim(xmin, xmax), ax.set_ylim(ymin, ymax), ax.set_aspect("equal")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def cells_of(gmap: GainMap, path) -> np.ndarray:
    """The waypoints (i, j) of a path in metres."""
    i, j = nearest_free(gmap, np.asarray(path, float))
    return np.stack([i, j], axis=1)
