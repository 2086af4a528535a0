"""The robot simulator's radio truth: what a robot's receiver really reads, which no map knows exactly.

    truth_db(t) = max(prior.gain_db + delta(t) + S, FLOOR_DB)      [dB], NaN on obstacles

- `prior`: the twin's map (the gain map the robot world was built from), whatever backend made it;
- delta(t): what the events active at sim time t change (an access point switched off, moved, or its
  power changed), from the fast model backend (common/twin/model.py) as the difference
  (model map of the scene changed by those events) - (model map of the scene as is), each the best
  server's path gain max_k(PG_k + P_k) - P_ref with the scene's own reference power P_ref = max_k P_k
  (so "+6 dB on the only access point" is +6 dB everywhere, and "off" removes it: with none left the
  receiver reads FLOOR_DB).  No events, no shadowing: the truth IS the prior, cell for cell;
- S: log-normal shadowing, a stationary Gaussian random field of std `shadowing_db` with the Gaussian
  covariance sigma^2 exp(-(h / L)^2) at lag h, L = `correlation_m` (`shadowing_field`), seeded;
- a measurement (`RadioTruth.sample`) reads the truth at the true position, bilinear between the four
  surrounding waypoints (the free ones only, their weights renormalized, so a wall's NaN never leaks
  in; the nearest free waypoint where none of the four is free), plus noise N(0, noise_db^2).

Events take effect at `at_s` simulated seconds after the drive started, or at `at_fraction` of the
planned path: `TruthParams.resolved(duration_s)` turns a fraction into at_s = fraction x duration_s
when the drive starts (the robot's nominal drive time, planned length / top speed).  Each distinct
event state is computed once, on construction.  The seed draws the shadowing field and the noise
from two independent streams (numpy's SeedSequence(seed).spawn(2)).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from typing import ClassVar

import numpy as np
from scipy.signal import fftconvolve

from common.dtmap import gainmap_from_db, normalization
from common.errors import InputError
from common.gainmap import GainMap
from common.params import Params, param
from common.robot.result import nearest_free
from common.scenes import Scene
from common.twin.model import best_db

FLOOR_DB = -120.0   # what the receiver reads with no access point on: its noise floor (-100 dBm at 20 dBm sent)
KINDS = ("off", "move", "power")
MAX_EVENTS = 16
MAX_DELTA_DB = 60.0
_EVENT_KEYS = ("ap", "kind", "at_s", "at_fraction", "to", "delta_db")


@dataclasses.dataclass(frozen=True)
class Event:
    """One change of the truth: access point `ap` switched off, moved `to` (x, y), or its power changed by
    `delta_db`, from `at_s` simulated seconds (or `at_fraction` of the planned path, until resolved)."""
    ap: int
    kind: str
    at_s: float | None = None
    at_fraction: float | None = None
    to: tuple[float, float] | None = None
    delta_db: float | None = None

    @classmethod
    def from_dict(cls, d, index: int = 0) -> "Event":
        """An event from its mapping, checked; InputError("bad_param") naming the event and its field.

        >>> Event.from_dict({"ap": 0, "kind": "move", "at_fraction": 0.5, "to": [1, 2]})
        Event(ap=0, kind='move', at_s=None, at_fraction=0.5, to=(1.0, 2.0), delta_db=None)
        >>> Event.from_dict({"ap": 0, "kind": "power", "at_s": 2})
        Traceback (most recent call last):
        ...
        common.errors.InputError: truth event 0: 'delta_db' must be a number in [-60, 60], got None
        """
        def bad(problem: str):
            return InputError("bad_param", f"truth event {index}: {problem}")

        def num(key, lo, hi):
            v = d.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
                raise bad(f"'{key}' must be a number in [{lo:g}, {hi:g}], got {v!r}")
            return float(v)

        if not isinstance(d, dict):
            raise bad(f"an event is a mapping {{ap, kind, at_s or at_fraction, ...}}, got {type(d).__name__}")
        unknown = sorted(set(d) - set(_EVENT_KEYS), key=str)
        if unknown:
            raise bad(f"unknown field(s) {', '.join(map(str, unknown))} (known: {', '.join(_EVENT_KEYS)})")
        ap, kind = d.get("ap"), d.get("kind")
        if isinstance(ap, bool) or not isinstance(ap, int) or not 0 <= ap < 256:
            raise bad(f"'ap' must be an access point's index, a whole number in [0, 255], got {ap!r}")
        if kind not in KINDS:
            raise bad(f"'kind' must be one of {', '.join(KINDS)}, got {kind!r}")
        if ("at_s" in d) == ("at_fraction" in d):
            raise bad("give exactly one of 'at_s' (simulated seconds) and 'at_fraction' (of the planned path)")
        if kind == "move" and not (isinstance(d.get("to"), (list, tuple)) and len(d["to"]) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in d["to"])):
            raise bad(f"a move event needs 'to': [x, y] in metres, got {d.get('to')!r}")
        for key, own in (("to", "move"), ("delta_db", "power")):
            if key in d and kind != own:
                raise bad(f"'{key}' belongs to a {own} event, not to '{kind}'")
        to = d.get("to")
        return cls(ap, kind, at_s=num("at_s", 0.0, 86400.0) if "at_s" in d else None,
                   at_fraction=num("at_fraction", 0.0, 1.0) if "at_fraction" in d else None,
                   to=(float(to[0]), float(to[1])) if kind == "move" else None,
                   delta_db=num("delta_db", -MAX_DELTA_DB, MAX_DELTA_DB) if kind == "power" else None)

    def to_dict(self) -> dict:
        """The event's mapping (its unset fields left out): `from_dict`'s input."""
        d = {k: getattr(self, k) for k in _EVENT_KEYS if getattr(self, k) is not None}
        return {**d, "to": list(self.to)} if self.to is not None else d


@dataclasses.dataclass(frozen=True)
class TruthParams(Params):
    """The truth's settings (common/params.py, strict: a message's JSON), and its events (`Event`).

    >>> TruthParams.from_dict({"noise_db": 1, "events": [{"ap": 0, "kind": "off", "at_s": 3}]}).events[0].at_s
    3.0
    >>> TruthParams(correlation_m=0)
    Traceback (most recent call last):
    ...
    common.errors.InputError: truth parameter 'correlation_m' must be a number in (0, 20] (m), got 0
    """

    label: ClassVar[str] = "the truth"
    strict: ClassVar[bool] = True

    shadowing_db: float = param(0.0, "std of the log-normal shadowing (0: none)", lo=0.0, hi=20.0, unit="dB")
    correlation_m: float = param(1.0, "the shadowing's correlation length L: correlation exp(-(h/L)^2) at lag h",
                                 lo=0.0, lo_open=True, hi=20.0, unit="m")
    noise_db: float = param(0.0, "std of a measurement's noise (0: none)", lo=0.0, hi=20.0, unit="dB")
    seed: int = param(0, "the shadowing field and the measurement noise", lo=0, hi=2**32 - 1)
    events: tuple = ()  # Events (or their mappings), at most MAX_EVENTS; not a param(): checked here

    @classmethod
    def where(cls, name: str) -> str:
        return f"truth parameter '{name}'"

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.events, (list, tuple)) or len(self.events) > MAX_EVENTS:
            raise InputError("bad_param", f"truth parameter 'events' must be a list of at most {MAX_EVENTS} events, "
                             f"got {type(self.events).__name__}")
        object.__setattr__(self, "events", tuple(Event.from_dict(e.to_dict() if isinstance(e, Event) else e, k)
                                                 for k, e in enumerate(self.events)))

    @classmethod
    def from_dict(cls, d: dict | None) -> "TruthParams":
        """The truth from a request's mapping (None: the prior as it is); unknown names refused."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise InputError("bad_param", f"the truth must be a mapping of its parameters, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names), key=str)
        if unknown:
            raise InputError("bad_param", f"unknown truth parameter(s) {', '.join(map(str, unknown))} "
                             f"(known: {', '.join(names)})")
        return cls(**d)

    def to_dict(self) -> dict:
        return {**super().to_dict(), "events": [e.to_dict() for e in self.events]}

    def resolved(self, duration_s: float) -> "TruthParams":
        """The events' at_fraction as at_s = fraction x duration_s (the drive's nominal time).

        >>> TruthParams(events=[{"ap": 0, "kind": "off", "at_fraction": 0.25}]).resolved(10).events[0].at_s
        2.5
        """
        return dataclasses.replace(self, events=tuple(
            dataclasses.replace(e, at_s=round(e.at_fraction * duration_s, 4), at_fraction=None)
            if e.at_fraction is not None else e for e in self.events))


def shadowing_field(shape, resolution: float, sigma_db: float, correlation_m: float, seed=0) -> np.ndarray:
    """A stationary Gaussian random field on a (ny, nx) grid: mean 0, std sigma_db, correlation
    exp(-(h / L)^2) at lag h [m], L = correlation_m.

    White N(0, 1) noise convolved with a Gaussian kernel of std L / 2 (the field's covariance is the
    kernel's self-convolution, a Gaussian of std L / sqrt(2)), the noise drawn on the grid padded by the
    kernel's reach (4 std) so that no cell sees an edge, the kernel scaled to unit norm: std sigma_db.
    `seed`: anything numpy's default_rng takes.

    >>> f = shadowing_field((300, 300), 0.1, 4.0, 1.0, seed=1)
    >>> f.shape, round(float(f.std()))
    ((300, 300), 4)
    """
    if sigma_db == 0:
        return np.zeros(shape)
    s = correlation_m / 2 / resolution  # the kernel's std in cells
    reach = max(1, math.ceil(4 * s))
    k1 = np.exp(-0.5 * (np.arange(-reach, reach + 1) / s) ** 2)
    noise = np.random.default_rng(seed).standard_normal((shape[0] + 2 * reach, shape[1] + 2 * reach))
    return sigma_db * fftconvolve(noise, np.outer(k1, k1) / np.sum(k1 ** 2), mode="valid")


def check_grid(scene: Scene, gmap: GainMap) -> None:
    """InputError("map_mismatch") unless the map lies on the scene's waypoint grid."""
    (x0, y0), shape = scene.grid()
    if not (gmap.shape == shape and abs(gmap.resolution - scene.resolution) < 1e-9
            and abs(gmap.origin[0] - x0) < 1e-6 and abs(gmap.origin[1] - y0) < 1e-6):
        raise InputError("map_mismatch", f"the gain map's grid ({gmap.shape[1]} x {gmap.shape[0]} at "
                         f"{gmap.resolution:g} m from {gmap.origin}) is not scene '{scene.name}''s "
                         f"({shape[1]} x {shape[0]} at {scene.resolution:g} m from ({x0:g}, {y0:g}))")


class RadioTruth:
    """The truth of one drive on the prior map's grid (see the module docstring).

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> lab, prior = load_scene("lab"), default_gainmap("lab")
    >>> truth = RadioTruth(lab, prior, TruthParams(events=[{"ap": 0, "kind": "power", "at_s": 5, "delta_db": -6}]))
    >>> x, y = prior.point(10, 10)
    >>> before, after = truth.sample(x, y, 0.0), truth.sample(x, y, 5.0)
    >>> round(before - float(prior.gain_db[10, 10]), 9), round(after - before, 9)
    (0.0, -6.0)
    >>> truth.truth_map(5.0).source["kind"], truth.truth_map(0.0).version == prior.version
    ('truth', True)
    """

    def __init__(self, scene: Scene, prior: GainMap, params: TruthParams | None = None):
        check_grid(scene, prior)
        if prior.gain_db is None:
            raise InputError("bad_map", f"the truth needs the prior map's path gain in dB; map '{prior.name}' "
                             "has no gain_db")
        self.scene, self.prior, self.params = scene, prior, params or TruthParams()
        self.free = prior.free & np.isfinite(prior.gain_db)
        self.norm = prior.normalization or normalization(prior.gain_db, self.free)
        field_seed, noise_seed = np.random.SeedSequence(self.params.seed).spawn(2)
        self.rng = np.random.default_rng(noise_seed)  # the measurement noise's default stream
        shadow = shadowing_field(prior.shape, prior.resolution, self.params.shadowing_db, self.params.correlation_m,
                                 field_seed)
        self.times, deltas, self._aps = self._events()
        self._truth = [np.where(self.free, np.maximum(prior.gain_db + d + shadow, FLOOR_DB), np.nan) for d in deltas]

    def _events(self):
        """(times, delta per state, access points per state): state k holds from times[k - 1] on."""
        scene = self.scene
        aps = [{"name": a.name, "position": [a.x, a.y], "frequency_ghz": a.frequency_ghz, "power_dbm": a.power_dbm}
               for a in scene.access_points]
        on = [True] * len(aps)
        for k, e in enumerate(self.params.events):
            if e.at_fraction is not None:
                raise InputError("bad_param", f"truth event {k}: resolve its at_fraction against the planned path "
                                 "first (TruthParams.resolved)")
            if e.ap >= len(aps):
                raise InputError("bad_param", f"truth event {k}: scene '{scene.name}' has no access point {e.ap} "
                                 f"(it has {len(aps)})")
            if e.kind == "move":
                try:
                    scene.move_access_point(e.ap, *e.to)
                except InputError as err:
                    raise InputError("bad_param", f"truth event {k}: {err.message}") from None
        events = sorted(self.params.events, key=lambda e: e.at_s)  # stable: equal times in the given order
        reference = max(a["power_dbm"] for a in aps)

        def best() -> np.ndarray:
            return best_db(scene, [a | {"index": i} for i, a in enumerate(aps) if on[i]], reference, self.prior.shape)

        times, deltas, states = [], [np.zeros(self.prior.shape)], [[dict(a) for a in aps]]
        base = best() if events else None
        for at in sorted({e.at_s for e in events}):
            for e in (e for e in events if e.at_s == at):
                if e.kind == "off":
                    on[e.ap] = False
                elif e.kind == "move":
                    aps[e.ap]["position"] = list(e.to)
                else:
                    aps[e.ap]["power_dbm"] += e.delta_db
            times.append(at)
            deltas.append(best() - base)
            states.append([dict(a) for a, o in zip(aps, on) if o])
        return times, deltas, states

    def _state(self, t: float) -> int:
        return bisect.bisect_right(self.times, t)

    def truth_db(self, t: float) -> np.ndarray:
        """The truth at sim time t [dB], (ny, nx), NaN on obstacles (do not modify it)."""
        return self._truth[self._state(t)]

    def sample(self, x, y, t: float, rng: np.random.Generator | None = None):
        """What the receiver reads at (x, y) [m] at sim time t: the truth there, bilinear over the free
        waypoints around, plus N(0, noise_db^2) drawn from `rng` (default: the truth's own noise stream).
        Scalars give a float, arrays an array.

        >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.5, 0.5, np.nan]]), gain_db=np.array([[-50.0, -60.0, np.nan]]))
        >>> from common.scenes import Scene, AccessPoint
        >>> s = Scene("s", (0.0, 2.0, -0.4, 0.4), 3.0, 1.0, 1.0, (AccessPoint("a", 0, 0, 2, 2.4, 20),))
        >>> RadioTruth(s, g).sample(np.array([0.5, 1.5, 2.0]), np.zeros(3), 0.0).tolist()  # a wall at x = 2
        [-55.0, -60.0, -60.0]
        """
        db = self.truth_db(t)
        (x0, y0), r, (ny, nx) = self.prior.origin, self.prior.resolution, self.prior.shape
        px, py = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        fx, fy = np.clip((px - x0) / r, 0, nx - 1), np.clip((py - y0) / r, 0, ny - 1)
        i, j = np.minimum(fx.astype(int), max(nx - 2, 0)), np.minimum(fy.astype(int), max(ny - 2, 0))
        i1, j1, wx, wy = np.minimum(i + 1, nx - 1), np.minimum(j + 1, ny - 1), fx - i, fy - j
        num, den = np.zeros(len(px)), np.zeros(len(px))
        for v, w in ((db[j, i], (1 - wx) * (1 - wy)), (db[j, i1], wx * (1 - wy)), (db[j1, i], (1 - wx) * wy),
                     (db[j1, i1], wx * wy)):
            ok = np.isfinite(v) & (w > 0)
            num[ok] += w[ok] * v[ok]
            den[ok] += w[ok]
        out = np.divide(num, den, out=np.zeros(len(px)), where=den > 0)
        lost = den == 0  # no free waypoint around: the nearest free one
        if lost.any():
            ci, cj = nearest_free(self.prior, np.stack([px[lost], py[lost]], axis=1))
            out[lost] = db[cj, ci]
        if self.params.noise_db:
            out = out + (rng or self.rng).normal(0.0, self.params.noise_db, out.shape)
        return float(out[0]) if np.ndim(x) == 0 and np.ndim(y) == 0 else out

    def truth_map(self, t: float) -> GainMap:
        """The truth at sim time t as a GainMap on the prior's grid with the prior's normalization (levels
        compare), its access points as they are then; `source` says whose truth it is and how it was made."""
        k = self._state(t)
        gmap = gainmap_from_db(self._truth[k], self.free, resolution=self.prior.resolution, origin=self.prior.origin,
                               name=self.prior.name, access_points=tuple(self._aps[k]), norm=self.norm)
        return gmap.replace(source={"kind": "truth", "by": "the robot simulator", "t": t, "prior": self.prior.version,
                                    "prior_source": self.prior.source, "params": self.params.to_dict()})
