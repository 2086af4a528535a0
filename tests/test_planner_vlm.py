"""The planner's VLM side (services/planner/vlm.py and the SCoTT pipeline, issue 20): a failover to a
site that reads no images re-plans the run for text, and a flood of `dt/vlm/sites/*` tokens is counted,
listed only boundedly and never tried, on two real Zenoh peers."""

import json
import time
import types

import pytest
import zenoh

from common import keys, schemas
from common.dtmap import default_gainmap
from common.errors import InputError, Unavailable
from common.scott import plan_scott
from common.scott.answers import Answer
from deploy.launcher import free_port
from services._runtime import zenoh_config
from services.planner.vlm import SiteAsk, VlmSites


def test_a_failover_to_a_site_without_vision_replans_the_run_for_text_and_an_image_run_stops():
    scot = {"strategy": "straight on", "reasoning": ["the direct route is short"]}
    script = [{**scot, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]},
              {**scot, "areas": [{"x": -2.2, "y": -1.0, "explanation": "the middle"}]},
              {**scot, "waypoints": [{"id": "p1", "explanation": "first"}]}]

    def text_only_site(answers):  # the vision site failed over (inside the ask) to one that reads no images
        def ask(messages, schema, **kw):
            if schemas.chat_images({"messages": messages}):
                raise InputError("no_vision", "the edge site's model m reads no images (--no-vision)")
            return Answer(answers.pop(0), site="edge")
        return ask

    gm, params = default_gainmap("lab"), {"n_areas": 1, "max_rounds": 0}
    r = plan_scott(gm, (-2.5, -1.0), (-1.5, -1.0), 0.1, text_only_site(list(script)), params, heatmap_png=b"png")
    assert r.feasible and r.scott["mode"] == "text" and not r.scott["errors"]
    assert r.scott["mode_switch"] == {"subtask": "coarse", "from": "image", "to": "text",
                                      "reason": "the edge site's model m reads no images (--no-vision)"}
    assert [c["image"] for c in r.scott["calls"]] == [True, False, False, False]
    assert "digital twin's heatmap" not in json.dumps(r.scott["calls"])  # no image note left in a text prompt
    image = plan_scott(gm, (-2.5, -1.0), (-1.5, -1.0), 0.1, text_only_site(list(script)), {**params, "text_mode": "image"},
                       heatmap_png=b"png")
    assert image.path is None and image.scott["mode"] == "image" and image.scott["mode_switch"] is None
    assert [e["error"] for e in image.scott["errors"]] == ["no_vision"]


@pytest.fixture
def bus():
    """Two Zenoh peers on loopback: the planner's session and everyone else's."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    planner = zenoh.open(zenoh_config("peer", listen=[endpoint]))
    others = zenoh.open(zenoh_config("peer", connect=[endpoint]))
    time.sleep(0.5)
    yield planner, others
    others.close()
    planner.close()


def test_5000_fake_site_tokens_are_counted_not_listed_and_never_tried_before_a_live_configured_site(bus, tmp_path):
    planner, others = bus
    sites = VlmSites(types.SimpleNamespace(session=planner, serve=lambda *a, **k: None), tmp_path / "vlm.json",
                     ["cloud", "edge"])

    def edge_chat(query):
        answer = schemas.chat_answer({"ok": True}, '{"ok": true}', tokens_in=1, tokens_out=1, latency_s=0.01,
                                     model="m", site="edge", response_format="json_schema", attempts=1,
                                     finish_reason="stop")
        query.reply(query.key_expr, schemas.encode(answer), encoding=schemas.MSGPACK)

    edge = [others.declare_queryable(keys.vlm_chat("edge"), edge_chat),
            others.liveliness().declare_token(keys.vlm_sites("edge"))]
    # a client's flood, one of them with a configured site's name but nothing behind it
    fakes = [others.liveliness().declare_token(keys.vlm_sites(f"fake{k:04d}")) for k in range(5000)]
    fakes.append(others.liveliness().declare_token(keys.vlm_sites("cloud")))
    deadline = time.monotonic() + 30
    while sites.message()["live_count"] < 5002:
        assert time.monotonic() < deadline, f"the planner saw {sites.message()['live_count']} of 5002 tokens"
        time.sleep(0.05)
    msg = sites.message()
    assert msg["live"] == ["cloud", "edge"] + [f"fake{k:04d}" for k in range(14)] and msg["live_count"] == 5002
    assert len(schemas.encode(msg)) < 1000  # a get's answer, the planner's health details, `scott-dt vlm status`
    assert sites.candidates() == ["cloud", "edge"]  # the configured order; the fakes are never tried
    ask = SiteAsk(planner, sites, 2.0, lambda: False)
    answer = ask([{"role": "user", "content": "hi"}], {"type": "object"})
    assert answer.site == "edge" and answer.content == {"ok": True}
    assert [(f["site"], f["error"]) for f in ask.report()["failovers"]] == [("cloud", "vlm_gone")]
    for token in fakes + edge:
        token.undeclare()


def _chat_site(session, site: str, answer_after_s: float, code: str = "vlm_unreachable"):
    """A VLM site whose model server is down (every chat answered `code`) for its first `answer_after_s`."""
    t0 = time.monotonic()

    def chat(query):
        if time.monotonic() - t0 < answer_after_s:
            query.reply_err(schemas.encode(schemas.error(code, f"{site} VLM's server is down", "unavailable")),
                            encoding=schemas.MSGPACK)
            return
        answer = schemas.chat_answer({"ok": True}, '{"ok": true}', tokens_in=1, tokens_out=1, latency_s=0.01,
                                     model="m", site=site, response_format="json_schema", attempts=1,
                                     finish_reason="stop")
        query.reply(query.key_expr, schemas.encode(answer), encoding=schemas.MSGPACK)

    return [session.declare_queryable(keys.vlm_chat(site), chat), session.liveliness().declare_token(keys.vlm_sites(site))]


@pytest.mark.parametrize("code", ["vlm_unreachable", "vlm_dropped", "vlm_busy"])
def test_a_site_whose_model_server_restarts_is_asked_again_within_the_jobs_wait(bus, tmp_path, code):
    """The edge model server crashed and restarts (compose's restart policy): its VLM service answers
    `code` for 3 s; a job with no other site waits for it (the compose test's model server kill) instead of
    failing no_vlm, and a job whose wait is shorter than the outage fails naming the site."""
    planner, others = bus
    sites = VlmSites(types.SimpleNamespace(session=planner, serve=lambda *a, **k: None), tmp_path / "vlm.json", ["edge"])
    edge = _chat_site(others, "edge", 3.0, code)
    deadline = time.monotonic() + 10
    while sites.candidates() != ["edge"]:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    t0 = time.monotonic()
    answer = SiteAsk(planner, sites, 2.0, lambda: False)([{"role": "user", "content": "hi"}], {"type": "object"})
    assert answer.site == "edge" and time.monotonic() - t0 >= 2.9
    short = SiteAsk(planner, sites, 2.0, lambda: False, wait_s=1.0)
    edge += _chat_site(others, "edge-2", 1e9, code)  # never back
    short.sites = VlmSites(types.SimpleNamespace(session=planner, serve=lambda *a, **k: None), tmp_path / "v2.json",
                           ["edge-2"])
    deadline = time.monotonic() + 10
    while short.sites.candidates() != ["edge-2"]:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    with pytest.raises(Unavailable, match=r"no VLM site could answer \(edge-2: edge-2 VLM's server is down") as e:
        short([{"role": "user", "content": "hi"}], {"type": "object"})
    assert e.value.code == "no_vlm" and {f["error"] for f in short.report()["failovers"]} == {code}
    for token in edge:
        token.undeclare()
