"""Typed errors with stable machine-readable codes, one class per kind of failure.

| class          | kind          | CLI exit | meaning                                              |
|----------------|---------------|----------|------------------------------------------------------|
| `InputError`   | `input`       | 2        | bad input from a user or client: fix the request     |
| `Unavailable`  | `unavailable` | 3        | no router, no solver, no VLM site, service gone       |
| `Busy`         | `unavailable` | 3        | over capacity (code `busy`): retry after `retry_after_s` |
| `Timeout`      | `timeout`     | 4        | something did not answer in time                      |
| `InternalError`| `internal`    | 1        | a bug or an unexpected failure on the far side        |
| `Cancelled`    | `cancelled`   | 130      | the work was cancelled on request                     |

Services reply `{"error": code, "class": kind, "message": text}`; clients rebuild the
same class with `from_reply_error` (see docs/KEYS.md), so a remote timeout is a
`Timeout` here too.

Every code raised with a literal is catalogued in `CODES` (code, classes, meaning), and docs/ERRORS.md
is generated from it (`python -m common.errors`; `--check` exits 1 when the file is stale);
tests/test_errors.py keeps the catalogue, the code and README's error table in step.

>>> e = from_reply_error({"error": "no_solver", "class": "unavailable", "message": "no solver"})
>>> type(e).__name__, e.code, e.exit_code
('Unavailable', 'no_solver', 3)
>>> CODES["no_solver"].kinds, CODES["no_solver"].exit_codes
(('Unavailable',), (3,))
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path


class ScottError(Exception):
    """Base of every error scott-dt raises on purpose: a code and a message naming the problem."""

    kind = "internal"
    exit_code = 1
    title = "internal"  # the class as README.md's error table names it

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code
        self.message = message

    def to_dict(self) -> dict:
        return {"error": self.code, "class": self.kind, "message": self.message}


class InputError(ScottError, ValueError):
    """Bad input from a user or client: the message names the problem."""

    kind, exit_code, title = "input", 2, "bad input"


class Unavailable(ScottError):
    """A part the request needs is not there: no router, solver, VLM site or service."""

    kind, exit_code, title = "unavailable", 3, "unavailable"


class Busy(Unavailable):
    """The service is at capacity (code `busy`): nothing was queued; retry after `retry_after_s`.

    >>> e = from_reply_error(Busy("256 jobs queued or running", 2.5).to_dict())
    >>> type(e).__name__, e.code, e.kind, e.retry_after_s
    ('Busy', 'busy', 'unavailable', 2.5)
    """

    def __init__(self, message: str, retry_after_s: float = 1.0, code: str = "busy"):
        super().__init__(code, message)
        self.retry_after_s = float(retry_after_s)

    def to_dict(self) -> dict:
        return {**super().to_dict(), "retry_after_s": self.retry_after_s}


class Timeout(ScottError):
    """Something did not answer within its time."""

    kind, exit_code, title = "timeout", 4, "timeout"


class InternalError(ScottError):
    """A failure that is nobody's input: a bug, or a part that broke unexpectedly."""

    kind, exit_code, title = "internal", 1, "internal"


class Cancelled(ScottError):
    """The work was cancelled on request."""

    kind, exit_code, title = "cancelled", 130, "cancelled"


CLASSES: dict[str, type[ScottError]] = {c.kind: c for c in (InputError, Unavailable, Timeout, InternalError,
                                                            Cancelled)}
# codes older peers send without a class
_LEGACY = {"no_solver": Unavailable, "unavailable": Unavailable, "unreachable": Unavailable, "timeout": Timeout,
           "internal": InternalError, "cancelled": Cancelled}


def from_reply_error(msg: dict) -> ScottError:
    """The error a service replied with, as the class it was raised as."""
    code = str(msg.get("error", "remote"))
    if code == "busy":
        try:
            retry = float(msg.get("retry_after_s", 1.0))
        except (TypeError, ValueError):
            retry = 1.0
        return Busy(str(msg.get("message", "")), retry if 0 <= retry < 3600 else 1.0)
    cls = CLASSES.get(str(msg.get("class")), _LEGACY.get(code, InputError))
    return cls(code, str(msg.get("message", "")))


# -- the catalogue ------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Code:
    """One error code: the classes it is raised as (two only where stated in `meaning`) and what it means."""
    code: str
    kinds: tuple[str, ...]  # class names: InputError, Unavailable, Busy, Timeout, InternalError, Cancelled
    meaning: str

    @property
    def exit_codes(self) -> tuple[int, ...]:
        return tuple(BY_NAME[k].exit_code for k in self.kinds)


def _c(code: str, kinds: str, meaning: str) -> tuple[str, Code]:
    return code, Code(code, tuple(kinds.split()), meaning)


_I, _U, _T, _X, _C = "InputError", "Unavailable", "Timeout", "InternalError", "Cancelled"
CODES: dict[str, Code] = dict([
    _c("at_wall", _I, "a robot placed closer to the room's wall than its body allows"),
    _c("backend_unavailable", _I, "the sionna map backend is not installed (pip install 'scott-dt[sionna]')"),
    _c("bad_access_point", _I, "an access point outside the room, in the receiver plane, of another frequency, or "
       "no such index"),
    _c("bad_answer", f"{_I} {_X}", "a model answer that is not usable: InternalError from the VLM service (not JSON, "
       "not the schema, too long); InputError from SCoTT when no round gave a usable answer (common/scott/calls.py)"),
    _c("bad_ask", _X, "a SCoTT model call returned something other than an Answer (a bug)"),
    _c("bad_attachment", _I, "an rmw_zenoh attachment that is not 33 bytes of sequence, timestamp and GID"),
    _c("bad_config", _I, "a Zenoh config file that cannot be read or parsed"),
    _c("bad_content_type", _I, "a web-view action without a JSON body (HTTP 400)"),
    _c("bad_definition", _I, "a ROS 2 message, service or action definition that does not parse"),
    _c("bad_focus", _I, "a malformed focus: areas, corridors or a focus file"),
    _c("bad_frame", _I, "a ROS goal in another frame than the map's"),
    _c("bad_import", _I, "an import (points, radio map, JSON) that cannot be read or makes no map"),
    _c("bad_key", _I, "a key expression that is not the shape its service serves (no wildcards where one key is "
       "meant)"),
    _c("bad_length", _I, "a web-view action whose Content-Length is not one whole number of bytes (HTTP 400)"),
    _c("bad_map", _I, "a malformed gain map: grid, resolution, origin, gains, no free waypoint"),
    _c("bad_material", _I, "a wall or box material that is unknown or not defined at the scene's frequency"),
    _c("bad_message", _I, "a message that is not what its key carries: kind, fields, types, bounds, CDR"),
    _c("bad_name", _I, "a name (scene, job, robot, instance, site, ROS name) that cannot be one key chunk"),
    _c("bad_normalization", _I, "a dB normalization whose db_max does not exceed db_min"),
    _c("bad_occupancy", _I, "an occupancy map (map_server YAML and image) that cannot be read or is malformed"),
    _c("bad_output", _I, "an output path of the wrong suffix, in a missing folder, or not writable"),
    _c("bad_param", _I, "a parameter (method, robot, selector, CLI flag) of the wrong type, outside its range, "
       "or unknown"),
    _c("bad_path", _I, "a path that is not a list of finite [x, y] points, or a path file that cannot be read"),
    _c("bad_places", _I, "a spoken request's places that do not map names to points"),
    _c("bad_planner", _U, "no reply to a submit carried the planner's signature, to a client with the service key "
       "(a duplicate plan queryable, or another deployment's key)"),
    _c("bad_point", _I, "a start, goal or pose that is not a finite point (x, y)"),
    _c("bad_pose", _I, "a robot pose that is not finite numbers"),
    _c("bad_render", _I, "a heatmap render request: width, overlay paths, colours, points"),
    _c("bad_request", _I, "a spoken request that is empty or longer than 2,000 characters"),
    _c("bad_resolution", _I, "a grid resolution that is not positive or gives too many waypoints"),
    _c("bad_resume", _I, "an evaluation folder to resume without its stored request (request.json), or a flag "
       "given with --resume that contradicts the stored request"),
    _c("bad_result", _I, "a result file without a method and a path"),
    _c("bad_robot", _I, "a robot id that is not a non-empty string"),
    _c("bad_run", _I, "a run record of an evaluation that cannot be read or is not one"),
    _c("bad_samples", _I, "ray samples that are not a positive whole number, or given to the model backend"),
    _c("bad_scenarios", _I, "a malformed scenarios file"),
    _c("bad_scene", _I, "a malformed scene: numbers, lists, boxes, a scene file that cannot be read"),
    _c("bad_signature", _I, "a gain map without the gainmap service's signature (ignored)"),
    _c("bad_solver", _U, "no solver gave a validly signed answer: is the service key shared?"),
    _c("bad_template", _X, "a SCoTT prompt template that is missing or uses an unknown placeholder"),
    _c("bad_threshold", _I, "a gain threshold G outside [0, 1], not finite, or of an unknown unit"),
    _c("bad_topic", _I, "a ROS goal topic that names no robot or threshold"),
    _c("bad_type", _I, "a ROS 2 type name that is malformed, undefined or has no REP-2011 field type"),
    _c("bad_version", _I, "a message of another schema version than this one's"),
    _c("busy", "Busy", "the service holds its most jobs: nothing was queued; retry after retry_after_s"),
    _c("cancelled", _C, "the work was cancelled on request (Ctrl-C, scott-dt cancel, a cancelled job)"),
    _c("empty_path", _I, "a path without points"),
    _c("foreign_host", _I, "a web-view request whose Host is not the view's own address: DNS rebinding, or a "
       "reverse proxy's name missing from --allowed-hosts (HTTP 403, class 'forbidden')"),
    _c("foreign_origin", _I, "a web-view request sent from another site's page (its Origin; HTTP 403, class "
       "'forbidden')"),
    _c("in_obstacle", _I, "a start, goal or point that lies in an obstacle"),
    _c("internal", _X, "an unexpected exception in a service: a bug (the service logs it and stays up)"),
    _c("interrupted", _U, "a job running when its service stopped, of a kind not resumed after a restart"),
    _c("job_store", _U, "the job database cannot be opened or written"),
    _c("length_required", _I, "a web-view action without a Content-Length, or a chunked one (HTTP 411)"),
    _c("map_mismatch", _I, "a gain map whose grid is not the scene's"),
    _c("misaligned", _I, "a gain layer and an obstacle layer that do not cover the same cells"),
    _c("missing_param", _I, "a required selector parameter (start, goal, job, the request text) is missing"),
    _c("missing_payload", _I, "a chat query without its chat_request payload"),
    _c("model_server_exited", _U, "the bundled model server exited while loading"),
    _c("model_server_timeout", _U, "the bundled model server did not answer within its start-up time"),
    _c("need_clarification", _I, "a spoken request the model could not map to a plan: the message is its question"),
    _c("no_heatmap", _U, "the heatmap service did not answer SCoTT's image request"),
    _c("no_map", _U, "no gain map has arrived yet: is the gainmap service up?"),
    _c("no_model", _I, "the bundled model is not installed and no model file was given"),
    _c("no_normalization", _I, "a threshold in dB for a map that records no dB normalization"),
    _c("no_path", _I, "a job that has no path (to draw or to drive)"),
    _c("no_pose", _I, "a ROS goal from a robot's pose before the robot has one"),
    _c("no_reference", f"{_I} {_U}", "the evaluation's reference site: InputError when it cannot run here (not a "
       "checkout), Unavailable when it did not start"),
    _c("no_solver", _U, "no live solver instance of the scene within --solver-wait, or it vanished twice"),
    _c("no_vision", _I, "a request with images to a site whose model reads none (--no-vision)"),
    _c("no_vlm", _U, "no VLM site is live, or none could answer"),
    _c("not_found", _I, "the web view has no such page or action (HTTP 404)"),
    _c("not_driving", _I, "a new path (a replan) for a robot whose drive has ended"),
    _c("not_ready", _I, "a job part, job result or trajectory that does not exist yet"),
    _c("off_map", _I, "a start, goal or point outside the map's bounds"),
    _c("path_at_wall", _I, "a path point closer to the room's wall than the robot's body allows"),
    _c("path_in_obstacle", _I, "a path point or segment in an obstacle"),
    _c("port_taken", _U, "another server answers on the model server's port"),
    _c("rate_conflict", _I, "a mission's physics or control rate differs from the running missions'"),
    _c("read_only", _I, "an action on a read-only web view (HTTP 403, sent with class 'forbidden')"),
    _c("remote", _I, "an error reply that is not an error message of ours (its text quoted)"),
    _c("robot_busy", _I, "a robot that is already driving: cancel its drive first"),
    _c("robot_exists", _I, "a robot id that is already in the world"),
    _c("robot_overlap", _I, "a robot placed where it would overlap another"),
    _c("robot_too_big", _I, "a robot body wider than the map's clearance from boxes"),
    _c("rotated_map", _I, "a ROS occupancy grid whose origin is rotated (scott-dt maps are axis-aligned)"),
    _c("stale_map", _I, "a gain map version that is no longer served"),
    _c("timeout", _T, "a solver or a query that did not answer within its time"),
    _c("too_deep", _I, "a message nested deeper than MAX_DEPTH levels"),
    _c("too_large", _I, "a payload, array or body over its size bound"),
    _c("unavailable", f"{_I} {_U}", "Unavailable: nothing answers the key (no such service up); InputError "
       "only from the heatmap service when the planner does not answer a job's path (services/heatmap: kept, it "
       "sets the exit code)"),
    _c("unconfirmed", _T, "the planner did not confirm the switch to a new VLM site"),
    _c("unknown_backend", _I, "a map backend that is not one of the known ones"),
    _c("unknown_job", _I, "no job of that id (finished jobs are kept for the last --keep)"),
    _c("unknown_method", _I, "a method that is not in the registry, or that runs on another service"),
    _c("unknown_robot", _I, "no robot of that id"),
    _c("unknown_scenario", _I, "no scenario of that name"),
    _c("unknown_scene", _I, "no bundled scene of that name and no such scene file"),
    _c("unknown_site", _I, "the planner did not switch to the VLM site named"),
    _c("unreachable", f"{_I} {_U}", "Unavailable: no Zenoh router at the endpoint, or the query failed; InputError "
       "only from SCoTT when the goal cannot be reached from the start (common/scott/pipeline.py: kept)"),
    _c("unsupported", _I, "a feature this build of the service does not have"),
    _c("vlm_auth", _X, "the VLM site refused the API key (HTTP 401/403)"),
    _c("vlm_busy", _U, "the VLM site is rate limiting (HTTP 429) after the retries"),
    _c("vlm_dropped", _U, "the VLM site closed the connection before the answer was complete"),
    _c("vlm_failed", _X, "a SCoTT model call failed unexpectedly"),
    _c("vlm_gone", _U, "the VLM site chosen for a call did not answer"),
    _c("vlm_not_found", _X, "the VLM site has no /chat/completions or no such model (HTTP 404)"),
    _c("vlm_rejected", _I, "the VLM site refused the request (HTTP 4xx: e.g. context too long)"),
    _c("vlm_server_error", _X, "the VLM site failed (HTTP 5xx) after the retries"),
    _c("vlm_timeout", _T, "the VLM site did not answer within the request's time"),
    _c("vlm_unavailable", _U, "the VLM site answered HTTP 502/503/504 after the retries"),
    _c("vlm_unreachable", _U, "no connection to the VLM site"),
])
BY_NAME: dict[str, type[ScottError]] = {c.__name__: c for c in (*CLASSES.values(), Busy)}
ERRORS_FILE = Path(__file__).resolve().parents[1] / "docs" / "ERRORS.md"


def catalogue_markdown() -> str:
    """docs/ERRORS.md: the classes, then every code with its class(es), exit code(s) and meaning."""
    lines = ["# Error codes", "",
             "<!-- generated by `python -m common.errors` from common/errors.py (`CODES`): do not edit -->", "",
             "Every failure is one of these classes, with a stable code; a service replies",
             '`{"error": code, "class": kind, "message": text}` and the client rebuilds the class, so a CLI',
             "command ends with the class's exit code (README.md, *Using it*).", "",
             "| class | kind | exit | meaning |", "| --- | --- | --- | --- |"]
    lines += [f"| `{c.__name__}` | {c.kind} | {c.exit_code} | {c.__doc__.splitlines()[0]} |" for c in BY_NAME.values()]
    lines += ["", "| code | class | exit | meaning |", "| --- | --- | --- | --- |"]
    lines += [f"| `{c.code}` | {', '.join(c.kinds)} | {', '.join(map(str, c.exit_codes))} | {c.meaning} |"
              for c in sorted(CODES.values(), key=lambda c: c.code)]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m common.errors", description="write docs/ERRORS.md from CODES")
    p.add_argument("--check", action="store_true", help="exit 1 when docs/ERRORS.md is stale, instead of writing")
    args = p.parse_args(argv)
    text = catalogue_markdown()  # written as common.files.generated writes, which this bottom module cannot import
    if args.check:
        if not ERRORS_FILE.is_file() or ERRORS_FILE.read_text() != text:
            print(f"{ERRORS_FILE.name} is stale: run `python -m common.errors`", file=sys.stderr)
            return 1
        return 0
    ERRORS_FILE.write_text(text)
    print(f"wrote {ERRORS_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
