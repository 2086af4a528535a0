"""Every message scott-dt sends over Zenoh, and the selector parameters it accepts.

Messages are maps with a schema version `"v"` and a `"kind"`.  On the wire they
are msgpack (`application/msgpack`) by default, or JSON (`application/json`)
when the query says `encoding=json` — readable through curl and the REST plugin.
numpy arrays travel as `{"dtype", "shape", "data"}`: `data` is the raw
little-endian bytes in msgpack and a flat list (NaN as null) in JSON.
Errors are `{"v", "kind": "error", "error": <code>, "class": <kind>, "message": <text>}`, the
class one of common/errors.py's kinds (input, unavailable, timeout, internal, cancelled).
Nothing received is trusted: decoding is bounded (size, nesting, numeric arrays; `wire`) and
every reader checks what it reads (`messages`, `params`, `vlm`).
Pure: no networking here; services and clients both build on it (docs/KEYS.md).

    wire      encodings, bounded decode, arrays, error messages
    messages  gain maps, plan requests/results, jobs, robots, health, scenes
    params    selector parameters (plan, heatmap), points and focus discs against a map
    vlm       the VLM site choice and chat completions
    twin      what a robot measures (the twin's loop)
"""

from common.schemas.messages import *  # noqa: F401,F403  (its __all__: a new message is one place)
from common.schemas.params import (HEATMAP_WIDTH, MAX_HEATMAP_JOBS, PAGE_DEFAULT, PAGE_MAX, REST_PARAMS,  # noqa: F401
                                   WAIT_DEFAULT_S, WAIT_MAX_S, HeatmapQuery, PlanQuery, focus_on_map, on_map,
                                   parse_focus_param, parse_heatmap_params, parse_page_params, parse_plan_params,
                                   parse_point, parse_wait, reply_encoding)
from common.schemas.twin import (MAX_BATCH, MAX_PATH_POINTS, REASONS, Measurements, measurements_from_msg,  # noqa: F401
                                 measurements_msg, robot_path_from_msg, robot_path_msg)
from common.schemas.vlm import (CHAT_MAX_BYTES, CHAT_MAX_TIMEOUT_S, CHAT_MAX_TOKENS, CHAT_ROLES,  # noqa: F401
                                MAX_VLM_SITES, chat_answer, chat_images, chat_request, chat_request_from_msg,
                                vlm_config, vlm_config_from_msg)
from common.schemas.wire import (FORMATS, JSON, MAX_ARRAY_ELEMENTS, MAX_DEPTH, MAX_MESSAGE_BYTES,  # noqa: F401
                                 MAX_QUERY_BYTES, MSGPACK, PNG, V, array_from_msg, array_to_msg, check_size,
                                 check_values, decode, encode, error, error_from, expect, from_reply, from_sample,
                                 jsonable, shown)
