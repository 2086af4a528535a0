"""The real web service attacked, without a browser (issue 20 §2, §3): who calls (a rebound host, a foreign
origin), bodies whatever Content-Length says, idle and half-sent connections; against the launcher's system.
The same handler in-process: tests/test_web_bounds.py."""

import http.client
import json
import os
import socket
import struct
import time
import urllib.request
from pathlib import Path

from common import keys
from tests.e2e.conftest import wait_for
from tests.test_web_bounds import answer, closed_by_server, raw


def web_port(system) -> int:
    return int(system.web_url.rstrip("/").rpartition(":")[2])


def threads_of(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def test_the_web_service_refuses_a_rebound_host_and_a_foreign_origin(system, client):
    port, active = web_port(system), client.get_one(keys.VLM_CONFIG)["active"]
    body = json.dumps({"site": "cloud" if active != "cloud" else "edge"})

    def send(method, path, headers):
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request(method, path, body if method == "POST" else None, {"Content-Type": "application/json", **headers})
        r = conn.getresponse()
        out = r.status, json.loads(r.read())
        conn.close()
        return out

    rebound = {"Host": f"rebound.example:{port}"}  # a page of rebound.example, its name rebound to 127.0.0.1
    for method, path, headers, code in (("POST", "/api/vlm", rebound, "foreign_host"),
                                        ("POST", "/api/vlm", {"Origin": "http://attacker.example"}, "foreign_origin"),
                                        ("GET", "/api/state", rebound, "foreign_host")):  # nor read the twin
        status, reply = send(method, path, headers)
        assert (status, reply["error"]) == (403, code), (method, headers)
    assert client.get_one(keys.VLM_CONFIG)["active"] == active  # the VLM site was not switched
    assert send("GET", "/api/state", {"Host": f"localhost:{port}", "Origin": f"http://localhost:{port}"})[0] == 200


def test_the_web_service_bounds_every_body_whatever_content_length_says(system):
    port = web_port(system)
    rss0 = int(Path(f"/proc/{system.pid('web-1')}/statm").read_text().split()[1])
    for length, status, code in (("-1", 400, "bad_length"), ("abc", 400, "bad_length"), (None, 411, "length_required"),
                                 ("200000000", 413, "too_large")):
        head = (f"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                + (f"Content-Length: {length}\r\n" if length else "") + "\r\n")
        got = answer(raw(port, head.encode() + b'{"start": [0, 0]}'))
        assert (got[0], got[1]["error"]) == (status, code), length
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:  # -1, then a large body: not read to EOF
        s.sendall(f"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                  "Content-Length: -1\r\n\r\n".encode())
        assert answer(s.recv(65536))[0] == 400
        try:
            for _ in range(200):
                s.sendall(b"x" * 1_000_000)
        except OSError:
            pass  # the service closed the connection
    rss1 = int(Path(f"/proc/{system.pid('web-1')}/statm").read_text().split()[1])
    print(f"web-1 resident memory {rss0 * 4 / 1024:.0f} -> {rss1 * 4 / 1024:.0f} MiB")
    assert (rss1 - rss0) * 4096 < 50e6  # the 200 MB were not kept (before: 589 MB peak)
    assert urllib.request.urlopen(system.web_url + "api/state", timeout=10).status == 200


def test_300_idle_sockets_cost_the_web_service_no_thread_and_are_closed(system):
    port, pid = web_port(system), system.pid("web-1")
    threads0 = threads_of(pid)
    idle = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in range(300)]
    time.sleep(1.0)
    threads = threads_of(pid)
    print(f"300 idle sockets: web-1 threads {threads0} -> {threads}")
    assert threads <= threads0 + 5  # before: one thread each (321)
    assert urllib.request.urlopen(system.web_url + "api/state", timeout=10).status == 200  # during the attack
    wait_for(lambda: all(closed_by_server(s) for s in idle), 60, "the idle sockets closed by the web service")
    for s in idle:
        s.close()


def test_half_sent_requests_leave_no_traceback_in_the_web_services_log(system):
    port, log = web_port(system), system.log_dir / "web-1.log"
    lines0 = log.read_text(errors="replace").count("\n")
    halves = [f"POST /api/plan HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
              "Content-Length: 100\r\n\r\n{\"start\"", f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAccept:",
              f"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n"]  # then gone before the answer
    for k in range(150):
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # a reset, not a FIN
            s.sendall(halves[k % 3].encode())
    time.sleep(2.0)
    assert urllib.request.urlopen(system.web_url + "api/state", timeout=10).status == 200
    new = log.read_text(errors="replace").splitlines()[lines0:]
    assert not [line for line in new if "Traceback" in line or "Error" in line], new[:20]
