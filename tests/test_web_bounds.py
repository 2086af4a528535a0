"""The web view attacked over raw sockets, in process: who calls (Host, Origin: DNS rebinding), bodies whatever
Content-Length says, idle and slow connections, clients that leave mid-request (issue 20 §2, §3; against the
real service: tests/e2e/test_web_attacks.py)."""

import http.client
import json
import logging
import socket
import struct
import threading
import time

import pytest

from common.errors import InputError
from services.web import httpd
from services.web.httpd import WebServer
from services.web.server import Actions, handler_class
from services.web.hub import Hub
from services.web.state import TwinState
from tests.test_web import FakeClient, call, web  # noqa: F401 (web: the fixture, a full and a read-only view)


# -- who calls: Host and Origin (DNS rebinding) ---------------------------------------------------------
def raw(port, data: bytes, timeout=5.0) -> bytes:
    """Send raw bytes, return everything the server answers until it closes (or `timeout`)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(data)
        s.shutdown(socket.SHUT_WR)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
        return out


def answer(reply: bytes) -> tuple[int, dict]:
    head, _, body = reply.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body) if body else {}


def test_a_request_naming_another_site_is_refused_whatever_its_method(web):
    port, client, _, read_only = web
    rebound = {"Host": f"evil.example:{port}"}  # a page of evil.example that rebound its name to 127.0.0.1
    for method, path in (("GET", "/"), ("GET", "/api/state"), ("GET", "/events"), ("POST", "/api/plan"),
                         ("POST", "/api/vlm")):
        for headers, code in ((rebound, "foreign_host"), ({"Origin": "http://evil.example"}, "foreign_origin"),
                              ({"Origin": "null"}, "foreign_origin"), ({"Host": f"localhost:{port + 1}"}, "foreign_host")):
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            conn.request(method, path, b'{"site": "cloud"}', {"Content-Type": "application/json", **headers})
            r = conn.getresponse()
            reply = json.loads(r.read())
            assert (r.status, reply["error"], reply["class"]) == (403, code, "forbidden"), (method, path, headers)
            conn.close()
    assert client.calls == []  # nothing planned, no VLM site switched
    assert answer(raw(port, b"GET /api/state HTTP/1.0\r\n\r\n"))[1]["error"] == "foreign_host"  # no Host at all
    for host, origin in ((f"localhost:{port}", None), (f"127.0.0.1:{port}", f"http://localhost:{port}"),
                         (f"[::1]:{port}", f"http://127.0.0.1:{port}"), (f"LOCALHOST.:{port}", None)):
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        conn.request("GET", "/api/state", headers={"Host": host, **({"Origin": origin} if origin else {})})
        assert conn.getresponse().status == 200, (host, origin)
        conn.close()


def test_a_wildcard_listen_answers_the_machines_names_and_addresses_and_the_allowed_hosts():
    hub = Hub(TwinState("lab"))
    server = WebServer(("0.0.0.0", 0), handler_class(hub, Actions(FakeClient(), "lab", hub), {}, True),
                       url="http://twin.example/", allowed=["proxy.example", "other.example:9"])
    port = server.server_address[1]
    try:
        hosts = server.hosts
        assert all(hosts.allows(f"{h}:{port}") for h in ("localhost", "127.0.0.1", "[::1]", "10.1.2.3",
                                                           socket.gethostname()))
        assert hosts.allows("twin.example") and hosts.allows("proxy.example:443") and hosts.allows("other.example:9")
        assert not any(hosts.allows(h) for h in (f"evil.example:{port}", "10.1.2.3:9", "twin.example:8088",
                                                 "other.example:10", f"127.0.0.1.evil.example:{port}", ""))
        assert hosts.refusal("proxy.example", "https://proxy.example") is None
        assert hosts.refusal("proxy.example", "ftp://proxy.example")["error"] == "foreign_origin"
    finally:
        server.server_close()
    with pytest.raises(InputError, match="is not HOST"):
        WebServer(("127.0.0.1", 0), handler_class(hub, None, {}, True), allowed=["a b"])


# -- bodies: every read bounded, whatever Content-Length says -----------------------------------------------
def test_a_body_is_taken_only_with_a_sane_content_length_and_the_server_stays_up(web):
    port, client, _, read_only = web
    head = f"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
    cases = [("Content-Length: -1\r\n", b"x" * 1000, 400, "bad_length"),  # read to EOF before
             ("Content-Length: abc\r\n", b"{}", 400, "bad_length"),          # a traceback, no answer before
             ("Content-Length: 2\r\nContent-Length: 3\r\n", b"{}", 400, "bad_length"),
             ("", b"{}", 411, "length_required"),
             ("Transfer-Encoding: chunked\r\n", b"2\r\n{}\r\n0\r\n\r\n", 411, "length_required"),
             ("Content-Length: 200000000\r\n", b"x" * 1000, 413, "too_large"),  # refused before it is read
             (f"Content-Length: {'9' * 5000}\r\n", b"{}", 413, "too_large")]  # past int()'s 4,300 digits
    for header, body, status, code in cases:
        got = answer(raw(port, (head + header + "\r\n").encode() + body))
        assert (got[0], got[1]["error"]) == (status, code), header
    assert call(port, "GET", "/api/state")[0] == 200 and client.calls == []


# -- connections: the lobby, the cap, the deadline, quiet dropped clients -----------------------------------
@pytest.fixture
def small():
    """A view serving at most 3 connections at once, idle ones closed after 3 s."""
    hub = Hub(TwinState("lab"))
    server = WebServer(("127.0.0.1", 0), handler_class(hub, Actions(FakeClient(), "lab", hub), {}, False),
                       max_connections=3, idle_s=3.0, max_waiting=200)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server
    hub.close()
    server.shutdown()
    server.server_close()


def closed_by_server(s: socket.socket) -> bool:
    s.setblocking(False)
    try:
        return s.recv(1) == b""
    except BlockingIOError:
        return False
    except OSError:
        return True


def test_idle_sockets_cost_no_thread_are_closed_and_a_normal_request_still_works(small):
    port, threads = small.server_address[1], threading.active_count()
    idle = [socket.create_connection(("127.0.0.1", port)) for _ in range(150)]
    t0 = time.monotonic()
    while small.lobby.waiting() < 150 and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    assert small.lobby.waiting() == 150 and threading.active_count() <= threads  # no thread per idle socket
    assert call(small.server_address[1], "GET", "/api/state")[0] == 200  # during the attack
    while small.lobby.waiting() and time.monotonic() - t0 < 20:
        time.sleep(0.1)
    assert small.lobby.waiting() == 0 and all(closed_by_server(s) for s in idle)  # closed after idle_s
    for s in idle:
        s.close()


def test_connections_over_the_cap_are_answered_503_at_once(small):
    port = small.server_address[1]
    held = [socket.create_connection(("127.0.0.1", port)) for _ in range(3)]
    for s in held:  # each speaks, then stalls mid-head: it holds a thread
        s.sendall(b"GET /api/state HTTP/1.1\r\n")
    t0 = time.monotonic()
    while small.serving < 3 and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    status, reply = answer(raw(port, f"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode()))
    assert (status, reply["error"], reply["class"]) == (503, "busy", "unavailable") and reply["retry_after_s"] == 1.0
    for s in held:
        s.close()
    t0 = time.monotonic()
    while small.serving and time.monotonic() - t0 < 10:
        time.sleep(0.02)
    assert call(port, "GET", "/api/state")[0] == 200


def test_a_request_sent_a_byte_at_a_time_ends_at_its_deadline(small, monkeypatch):
    monkeypatch.setattr(httpd, "REQUEST_S", 1.0)
    port = small.server_address[1]
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        for c in f"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nX-Slow: {'a' * 200}".encode():
            try:
                s.send(bytes([c]))
            except OSError:
                break
            if closed_by_server(s):
                break  # at its deadline, before the head was whole: each byte came well within REQUEST_S
            s.setblocking(True)
            time.sleep(0.02)
        else:
            pytest.fail("a head sent a byte at a time for 5 s was still waited on")


def test_a_client_that_leaves_mid_request_leaves_no_traceback(web, caplog, capfd):
    port, *_ = web
    caplog.set_level(logging.DEBUG, "scott-dt")
    halves = [f"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
              "Content-Length: 100\r\n\r\n{\"start\"", f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAccept:"]
    for k in range(20):
        with socket.create_connection(("127.0.0.1", port)) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # a reset, not a FIN
            s.sendall(halves[k % 2].encode())
            time.sleep(0.01)
    time.sleep(0.5)
    assert call(port, "GET", "/api/state")[0] == 200
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err and not [r for r in caplog.records if r.exc_info]
