"""vlm: one VLM site (edge or cloud) — an OpenAI-compatible chat-completions endpoint on the bus.

inputs:  get dt/vlm/<site>/chat   payload: a `chat_request` (msgpack; JSON with `;encoding=json` in the
                                  selector and a JSON payload): messages, schema, max_tokens, temperature, timeout_s
outputs: reply a `chat_answer`: content (the parsed JSON object), raw, tokens_in, tokens_out, latency_s,
         model, site, response_format (json_schema | json_object), attempts, finish_reason;
         or reply_err {error, class, message}: bad_answer, vlm_timeout, vlm_unreachable, no_vision, ...
         liveliness dt/vlm/sites/<site>; liveliness + get dt/health/vlm/<instance> (details: site, model,
         base_url, vision, response_format, requests, errors, latency_p50_s, tokens_per_s, last_error)
         HTTP POST <base-url>/chat/completions (services/vlm/chat.py: deadline, retries, format fallback)
         (the site's API: --api / env SCOTT_VLM_API, one of services/vlm/chat.py's BACKENDS; default openai)
Clients must give their get a timeout longer than the request's timeout_s (and than the queue ahead of
it): a queryable can hold a query only as long as the caller's get timeout, Zenoh's default is 10 s,
and a VLM answer takes 30 s and more. The API key comes from an environment variable or a file, and
appears in no log line, reply, health message or error.
"""

import argparse
import collections
import logging
import os
import statistics
import sys
import threading
from pathlib import Path

from common import keys, schemas
from common.errors import InputError, ScottError
from services._runtime import Service, base_parser, msg_reply
from services.vlm.chat import BACKENDS

log = logging.getLogger("scott-dt")


class Stats:
    """Counts and recent latencies, for the health details."""

    def __init__(self, keep: int = 100):
        self.lock = threading.Lock()
        self.recent: collections.deque = collections.deque(maxlen=keep)  # (latency_s, tokens_out)
        self.requests, self.errors, self.last_error = 0, collections.Counter(), None

    def ok(self, answer: dict) -> None:
        with self.lock:
            self.requests += 1
            self.recent.append((answer["latency_s"], answer["tokens_out"] or 0))

    def failed(self, e: ScottError) -> None:
        with self.lock:
            self.requests += 1
            self.errors[e.code] += 1
            self.last_error = {"error": e.code, "class": e.kind, "message": e.message[:300]}

    def details(self) -> dict:
        with self.lock:
            latencies = [t for t, _ in self.recent]
            seconds = sum(latencies)
            return {"requests": self.requests, "errors": dict(self.errors), "last_error": self.last_error,
                    "latency_p50_s": round(statistics.median(latencies), 3) if latencies else None,
                    "tokens_per_s": round(sum(n for _, n in self.recent) / seconds, 1) if seconds else None}


class VlmService:
    def __init__(self, args, api_key: str | None):
        self.args, self.site = args, keys.vlm_site_name(args.site)
        self.endpoint = BACKENDS[args.api](args.base_url, args.model, site=self.site, api_key=api_key,
                                           retries=args.retries, max_answer_bytes=args.max_answer_bytes)
        self.stats = Stats()
        self.svc = Service("vlm", args, details=lambda: {
            "site": self.site, "model": args.model, "base_url": self.endpoint.base_url, "vision": args.vision,
            "response_format": self.endpoint.response_format, "timeout_s": args.timeout, "retries": args.retries,
            **self.stats.details()})
        self.svc.serve(keys.vlm_chat(self.site), self.chat, workers=args.workers, max_payload=schemas.CHAT_MAX_BYTES,
                       precheck=self.precheck)
        self.site_token = self.svc.session.liveliness().declare_token(keys.vlm_sites(self.site))

    def request(self, query) -> dict:
        """The query's checked chat request (InputError naming what is wrong): also the precheck that refuses
        bad input at once, while the model is busy with good requests."""
        if query.payload is None:
            raise InputError("missing_payload", "a chat query carries a chat_request as its payload")
        req = schemas.chat_request_from_msg(schemas.from_sample(query, max_bytes=schemas.CHAT_MAX_BYTES))
        if not self.args.vision and schemas.chat_images(req):
            raise InputError("no_vision", f"the {self.site} site's model {self.args.model} reads no images "
                             "(--no-vision): send the request in text mode")
        return req

    def precheck(self, query) -> None:
        try:
            self.request(query)
        except InputError as e:
            self.stats.failed(e)
            log.warning("chat refused: %s: %s", e.code, e.message)
            raise

    def chat(self, query, params):
        try:
            req = self.request(query)
            answer = self.endpoint.chat(req, self.svc.remaining(min(req["timeout_s"], self.args.timeout)))
        except ScottError as e:
            self.stats.failed(e)
            log.warning("chat failed: %s: %s", e.code, e.message)
            raise
        self.stats.ok(answer)
        log.info("chat: %s tokens in, %s out, %.2f s, %s, %d attempt(s)", answer["tokens_in"], answer["tokens_out"],
                 answer["latency_s"], answer["response_format"], answer["attempts"])
        return msg_reply(answer, params)


def api_key(args) -> str | None:
    """From the file if one is named, else from the named environment variable; None when neither is set."""
    if args.api_key_file:
        try:
            return Path(args.api_key_file).read_text().strip() or None
        except OSError as e:
            raise SystemExit(f"vlm: cannot read the API key file {args.api_key_file}: {e.strerror}") from None
    return os.environ.get(args.api_key_env) or None


def parser():
    env = os.environ.get
    p = base_parser("vlm", __doc__.splitlines()[0])
    p.add_argument("--site", default=env("SCOTT_VLM_SITE", "edge"), help="site name: edge, cloud (env SCOTT_VLM_SITE)")
    p.add_argument("--api", default=env("SCOTT_VLM_API", "openai"), choices=sorted(BACKENDS),
                   help="the site's API (env SCOTT_VLM_API; default openai: any OpenAI-compatible server)")
    p.add_argument("--base-url", default=env("SCOTT_VLM_URL", "http://127.0.0.1:8080/v1"),
                   help="OpenAI-compatible base URL, up to /v1 (env SCOTT_VLM_URL)")
    p.add_argument("--model", default=env("SCOTT_VLM_MODEL", "smollm2-135m-instruct"), help="env SCOTT_VLM_MODEL")
    p.add_argument("--api-key-env", default=env("SCOTT_VLM_API_KEY_ENV", "SCOTT_VLM_API_KEY"),
                   help="the environment variable holding the API key (default SCOTT_VLM_API_KEY)")
    p.add_argument("--api-key-file", default=env("SCOTT_VLM_API_KEY_FILE"),
                   help="a file holding the API key (env SCOTT_VLM_API_KEY_FILE); wins over --api-key-env")
    p.add_argument("--timeout", type=float, default=float(env("SCOTT_VLM_TIMEOUT", "120")),
                   help="the most seconds one request may take, whatever it asks (env SCOTT_VLM_TIMEOUT)")
    p.add_argument("--retries", type=int, default=int(env("SCOTT_VLM_RETRIES", "3")),
                   help="retries after 429/5xx/connection errors (env SCOTT_VLM_RETRIES)")
    p.add_argument("--max-answer-bytes", type=int, default=int(env("SCOTT_VLM_MAX_ANSWER_BYTES", str(1 << 20))),
                   help="the largest HTTP answer read (env SCOTT_VLM_MAX_ANSWER_BYTES)")
    p.add_argument("--vision", action=argparse.BooleanOptionalAction, default=env("SCOTT_VLM_VISION", "false") == "true",
                   help="the model reads images (env SCOTT_VLM_VISION=true|false; default false, as the bundled "
                   "model); without it, requests with image parts are refused with no_vision")
    p.add_argument("--workers", type=int, default=int(env("SCOTT_VLM_WORKERS", "4")),
                   help="requests handled at once (env SCOTT_VLM_WORKERS)")
    return p


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.api not in BACKENDS:  # argparse checks choices given as flags, not a default from the environment
        p.error(f"SCOTT_VLM_API={args.api!r} is not one of {', '.join(sorted(BACKENDS))}")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per chat of our own is enough
    return VlmService(args, api_key(args)).svc.run()


if __name__ == "__main__":
    sys.exit(main())
