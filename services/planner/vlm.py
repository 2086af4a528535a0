"""The planner's VLM sites: which are live, which is active, where to fail over, and the pipeline's `ask`.

Sites are VLM services (services/vlm), one per site (edge, cloud, ...), each with a liveliness
token `dt/vlm/sites/<site>` and a chat queryable `dt/vlm/<site>/chat`.  The planner holds only
names: the active site and the failover order, set by a put on `dt/vlm/config` and kept in a
state file, so the choice survives a planner restart.  Anyone on the router may declare a
`dt/vlm/sites/*` token: only the configured names are ever tried, and a listing shows how many are
live but names at most MAX_VLM_SITES (the configured ones first).
"""

from __future__ import annotations

import heapq
import json
import logging
import threading
import time
from pathlib import Path

import zenoh

from common import keys, schemas
from common.errors import Cancelled, InputError, ScottError, Timeout, Unavailable
from common.files import write_atomic
from common.scott import Answer
from services._runtime import get_replies, guard, live_name, msg_reply, refuse

log = logging.getLogger("scott-dt")
MAX_CONFIG_BYTES = 16 << 10  # a VLM config: a few site names
SITE_WAIT_S = 30.0  # how long a job waits, in all, for a gone site to be back (a router or a site restarting)
DOWN_RETRY_S = 2.0  # a site whose model server was down is asked again this long after
DOWN = ("vlm_unreachable", "vlm_dropped", "vlm_busy", "vlm_unavailable")  # its server restarting: try again later


class VlmSites:
    def __init__(self, svc, state_file: Path, default_order: list[str]):
        self.svc, self.state_file = svc, state_file
        self.lock = threading.Lock()
        self.live: set[str] = set()
        self.config = self._load() or schemas.vlm_config(default_order[0], default_order)
        self.tokens = svc.session.liveliness().declare_subscriber(keys.vlm_sites(), guard(self._on_token, "a VLM site"),
                                                                  history=True)
        svc.serve(keys.VLM_CONFIG, lambda q, p: msg_reply(self.message(), p, keys.VLM_CONFIG),
                  max_payload=MAX_CONFIG_BYTES)
        self.sub = svc.session.declare_subscriber(keys.VLM_CONFIG, guard(self._on_put, "a VLM config"))

    def _load(self) -> dict | None:
        try:
            return schemas.vlm_config_from_msg(schemas.decode(self.state_file.read_bytes(), schemas.JSON,
                                                              max_bytes=MAX_CONFIG_BYTES))
        except FileNotFoundError:
            return None
        except (OSError, InputError) as e:
            log.warning("ignored the VLM state file %s: %s", self.state_file, e)
            return None

    def _on_token(self, sample) -> None:
        site = live_name(sample, keys.parse_vlm_site)
        if site is None:
            return
        with self.lock:
            (self.live.add if sample.kind == zenoh.SampleKind.PUT else self.live.discard)(site)
            configured = site in self.config["order"]
        (log.info if configured else log.debug)("VLM site %s %s", site,
                                                "up" if sample.kind == zenoh.SampleKind.PUT else "gone")

    def _on_put(self, sample) -> None:
        try:
            config = schemas.vlm_config_from_msg(schemas.from_sample(sample, max_bytes=MAX_CONFIG_BYTES))
        except InputError as e:
            refuse("a VLM config", e.message)
            return
        with self.lock:
            self.config = config
        self.state_file.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.state_file, json.dumps(config).encode())
        log.info("VLM site -> %s (order %s)", config["active"], " > ".join(config["order"]))

    def message(self) -> dict:
        """The config and the live sites: how many, and the configured ones (in order) then the first
        others by name, MAX_VLM_SITES at most — a flood of tokens makes no flood of names."""
        with self.lock:
            order = self.config["order"]
            live = [s for s in order if s in self.live]
            live += heapq.nsmallest(schemas.MAX_VLM_SITES - len(live), self.live.difference(order))
            return schemas.vlm_config(self.config["active"], order, live, live_count=len(self.live))

    def candidates(self) -> list[str]:
        """Sites to try, in order: the active one first, then the failover order; live ones only."""
        with self.lock:
            return [s for s in self.config["order"] if s in self.live]

    def vision(self, site: str) -> bool:
        """Whether the site's model reads images (its VLM service says so in its health details)."""
        for reply in self.svc.session.get(keys.health("vlm"), timeout=2.0):
            if reply.ok:
                details = schemas.from_sample(reply.ok).get("details", {})
                if details.get("site") == site:
                    return bool(details.get("vision"))
        return False


class SiteAsk:
    """The pipeline's `ask` for one job: the first candidate site that answers; a site that fails
    (unavailable, timeout) is skipped for the rest of the job, and every failover is recorded.  A site
    that was gone (nothing answered its key) is tried again once it is live again, and one whose model
    server was down (unreachable, dropped, busy: restarting, as after a crash) again DOWN_RETRY_S later:
    when no site is left to ask, the job waits up to SITE_WAIT_S in all for one to come back (a router,
    a site or its model server restarting); the time spent asking a down site counts against it too.
    A site's refusal of the request itself (no_vision: it reads no images; bad_answer; ...) goes to the
    pipeline, which may re-plan the request for that site (text mode), and is recorded too."""

    def __init__(self, session, sites: VlmSites, timeout_s: float, should_stop, wait_s: float = SITE_WAIT_S):
        self.session, self.sites, self.timeout_s, self.should_stop = session, sites, timeout_s, should_stop
        self.wait_s = wait_s  # what is left of the job's wait for gone sites
        self.failed: list[dict] = []
        self.refused: list[dict] = []
        self.answered: list[str] = []
        self.skipped: set[str] = set()  # failed: not asked again in this job
        self.gone: set[str] = set()     # gone when asked: asked again once live again
        self.down: dict[str, float] = {}  # its server down when asked (monotonic time): asked again DOWN_RETRY_S later

    def first_site(self) -> str:
        sites = self.sites.candidates()
        if not sites:
            raise Unavailable("no_vlm", f"no VLM site is live (configured: {' > '.join(self.sites.config['order'])}; "
                              "see `scott-dt vlm status`)")
        return sites[0]

    def __call__(self, messages, schema, *, max_tokens: int = 512, temperature: float = 0.0,
                 seed: int | None = None) -> Answer:
        while True:
            answer = self._ask(messages, schema, max_tokens=max_tokens, temperature=temperature, seed=seed)
            if answer is not None:
                return answer
            if not self._one_back():
                tried = "; ".join(f"{f['site']}: {f['message']}" for f in self.failed) or "none live"
                raise Unavailable("no_vlm", f"no VLM site could answer ({tried})")

    def _one_back(self) -> bool:
        """Wait (within what is left of wait_s) until a site this job may ask is live: True, or False."""
        while self.wait_s > 0:
            live = self.sites.candidates()
            self.gone -= set(live)  # back: its token came again
            if self._askable(live):
                return True
            if self.should_stop():
                raise Cancelled("cancelled", "cancelled on request")
            time.sleep(0.2)
            self.wait_s -= 0.2
        return False

    def _askable(self, live: list[str]) -> list[str]:
        """The live sites this job may ask now: not failed, not gone, not down within DOWN_RETRY_S."""
        now = time.monotonic()
        return [s for s in live if s not in self.skipped and s not in self.gone
                and now - self.down.get(s, -DOWN_RETRY_S) >= DOWN_RETRY_S]

    def _ask(self, messages, schema, **kw) -> Answer | None:
        """The first site that answers, or None when every one this job may ask failed."""
        max_tokens, temperature, seed = kw["max_tokens"], kw["temperature"], kw["seed"]
        for site in self._askable(self.sites.candidates()):
            request = schemas.chat_request(messages, schema, max_tokens=max_tokens, temperature=temperature, seed=seed,
                                           timeout_s=self.timeout_s)
            t0 = time.perf_counter()
            try:
                replies = get_replies(self.session, keys.vlm_chat(site), payload=schemas.encode(request),
                                      timeout=self.timeout_s + 5.0, should_stop=self.should_stop)
                if not replies:
                    raise Unavailable("vlm_gone", f"VLM site {site} did not answer")
                a = schemas.from_reply(replies[0])
            except Cancelled:
                raise
            except ScottError as e:
                entry = {"site": site, "error": e.code, "class": e.kind, "message": e.message,
                         "after_s": round(time.perf_counter() - t0, 3)}
                if not isinstance(e, (Unavailable, Timeout)):
                    self.refused.append(entry)
                    raise
                self.failed.append(entry)
                if e.code == "vlm_gone":
                    self.gone.add(site)
                elif e.code in DOWN and self.wait_s > 0:
                    self.down[site] = time.monotonic()
                    self.wait_s -= entry["after_s"]  # asking a down site spends the job's wait too
                else:
                    self.skipped.add(site)
                log.warning("VLM site %s failed (%s); failing over", site, e.message)
                continue
            self.answered.append(site)
            return Answer(content=a["content"], raw=a.get("raw") or "", tokens_in=a.get("tokens_in") or 0,
                          tokens_out=a.get("tokens_out") or 0, latency_s=a.get("latency_s") or 0.0, site=site,
                          model=a.get("model") or "")
        return None

    def report(self) -> dict:
        """For the result: which sites answered, every failover with its reason, and each refusal."""
        return {"sites": sorted(set(self.answered)), "failovers": self.failed, "refused": self.refused,
                "order": self.sites.config["order"]}


def unanswered(report: dict) -> Unavailable | None:
    """A SiteAsk's report of a job -> the job's error when no site answered any call although some were
    tried (each failed or refused: the job must not end `done` as if the model had planned), naming
    each site and why; None when a site answered or none was asked (e.g. the goal is unreachable).

    >>> unanswered({"sites": [], "failovers": [{"site": "cloud", "error": "vlm_timeout", "message": "slow"}],
    ...             "refused": [{"site": "edge", "error": "no_vision", "message": "reads no images"}]}).message
    'no VLM site answered SCoTT: cloud: slow (vlm_timeout); edge: reads no images (no_vision)'
    >>> unanswered({"sites": ["edge"], "failovers": [{"site": "cloud", "error": "vlm_gone", "message": "gone"}]})
    """
    tried = report.get("failovers", []) + report.get("refused", [])
    if report["sites"] or not tried:
        return None
    why = dict.fromkeys(f"{f['site']}: {f['message']} ({f['error']})" for f in tried)  # once each, in order
    return Unavailable("no_vlm", f"no VLM site answered SCoTT: {'; '.join(why)}")
