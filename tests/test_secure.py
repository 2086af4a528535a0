"""The secure profile's parts without the system: certificates, the router's rules, the configs, compose."""

import json
import stat

import pytest
import yaml
import zenoh

from deploy import compose
from deploy.launcher import Launcher
from deploy.secure import IDENTITIES, write_secure
from deploy.secure.__main__ import main as pki_main
from deploy.secure.acl import SOLVER_INSTANCES, access_control, allowed
from deploy.secure.install import install_identities
from deploy.secure.pki import common_name
from tests.test_compose import compose_config


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return write_secure(tmp_path_factory.mktemp("pki"))


def test_every_identity_has_its_own_certificate_and_a_private_key(pki):
    assert oct(stat.S_IMODE(pki.root.stat().st_mode)) == "0o700"
    assert oct(stat.S_IMODE((pki.root / "ca.key").stat().st_mode)) == "0o600"
    for name in IDENTITIES:
        folder = pki.root / name
        assert common_name((folder / "cert.pem").read_bytes()) == name
        assert oct(stat.S_IMODE((folder / "key.pem").stat().st_mode)) == "0o600"
        assert not (folder / "ca.key").exists()  # the CA's key stays at the top
        config = zenoh.Config.from_file(str(pki.config(name)))  # zenoh's own reader takes it
        tls = json.loads(config.get_json("transport/link/tls"))
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(folder / "ca.pem")


def test_writing_again_keeps_the_ca_and_the_certificates(pki):
    before = {p: p.read_bytes() for p in pki.root.rglob("*.pem")}
    write_secure(pki.root)
    assert {p: p.read_bytes() for p in pki.root.rglob("*.pem")} == before


def test_a_certificate_of_another_ca_is_replaced(pki, tmp_path):
    other = write_secure(tmp_path)
    (pki.root / "client" / "cert.pem").write_bytes((other.root / "client" / "cert.pem").read_bytes())
    write_secure(pki.root)
    assert (pki.root / "client" / "cert.pem").read_bytes() != (other.root / "client" / "cert.pem").read_bytes()


def test_the_rules_grant_each_protected_key_to_its_owners_only():
    acl = access_control(solver_instances=["solver-1"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    cases = [  # (message, key, who may send it to the router)
        ("put", "dt/lab/jobs/ab12/result", {"planner", "router"}),
        ("put", "dt/lab/jobs/ab12/progress", {"planner", "solver", "router"}),
        ("put", "dt/lab/config", {"gainmap", "operator", "router"}),
        ("put", "dt/lab/gainmap", {"gainmap", "router"}),
        ("declare_queryable", "dt/lab/gainmap", {"gainmap", "router"}),
        ("put", "dt/vlm/config", {"operator", "router"}),
        ("query", "dt/lab/robot/r1/navigate", {"planner", "ros2", "operator", "router"}),
        ("query", "dt/lab/drives/d1/cancel", {"planner", "ros2", "operator", "router"}),
        ("declare_queryable", "dt/lab/solve/*", {"solver", "router"}),
        ("declare_queryable", "dt/lab/solve/*/@solver-1", {"solver", "router"}),
        ("liveliness_token", "dt/lab/solvers/solver-1", {"solver", "router"}),
        ("declare_queryable", "dt/lab/plan", {"planner", "router"}),
        ("liveliness_token", "dt/health/planner/planner-1", {"planner", "router"}),
        ("declare_queryable", "dt/vlm/edge/chat", {"vlm", "router"}),
        ("liveliness_token", "dt/vlm/sites/edge", {"vlm", "router"}),
        ("query", "dt/lab/solve/dpwastar", {"planner", "operator", "router"}),
    ]
    everyone = {*IDENTITIES, "operator"}
    for message, key, owners in cases:
        may = {cn for cn in everyone if allowed(acl, cn, message, key)}
        assert may == owners, (message, key, may)
    for key in ("dt/lab/plan", "dt/lab/ask", "dt/lab/jobs/ab12/result", "dt/lab/gainmap", "dt/lab/heatmap",
                "dt/health/planner/planner-1", "dt/vlm/config"):  # what an ordinary client may ask
        assert allowed(acl, "client", "query", key), key
    assert allowed(acl, "client", "declare_subscriber", "dt/**")  # reads are open to every certified client
    assert not allowed(acl, "client", "query", "dt/**")  # a query over everything reaches no service


def test_python_m_deploy_secure_writes_the_pki_and_the_compose_env(tmp_path, capsys):
    assert pki_main(["--dir", str(tmp_path / "pki"), "--host", "twin.example", "--operator", "alice"]) == 0
    env = dict(line.split("=", 1) for line in (tmp_path / "pki" / "secure.env").read_text().splitlines()
               if line and not line.startswith("#"))
    assert env["SCOTT_DT_COMPOSE_PKI"] == str((tmp_path / "pki").resolve())
    assert env["SCOTT_DT_COMPOSE_CONNECT"] == "tls/router:7447"
    assert common_name((tmp_path / "pki" / "alice" / "cert.pem").read_bytes()) == "alice"
    router = json.loads((tmp_path / "pki" / "router" / "zenoh-compose.json5").read_text().split("\n", 1)[1])
    assert router["listen"]["endpoints"] == ["tls/[::]:7447"]
    assert router["plugins"]["rest"]["http_port"] == "127.0.0.1:8999"  # the healthcheck's, container loopback
    operators = next(s for s in router["access_control"]["subjects"] if s["id"] == "operators")
    assert operators["cert_common_names"] == ["operator", "alice"]
    rest = json.loads((tmp_path / "pki" / "rest" / "zenoh-compose.json5").read_text().split("\n", 1)[1])
    assert rest["mode"] == "client" and rest["plugins"]["rest"]["http_port"] == "8000"


def test_compose_secure_profile_resolves_with_the_env_file(tmp_path):
    assert pki_main(["--dir", str(tmp_path / "pki")]) == 0
    done = compose_config(compose.COMPOSE_FILE, "--env-file", str(tmp_path / "pki" / "secure.env"),
                          "--profile", "secure")
    assert done.returncode == 0, done.stderr
    resolved = yaml.safe_load(done.stdout)["services"]
    assert resolved["router"]["command"] == ["-c", "/etc/scott-dt/pki/zenoh-compose.json5"]
    rest = resolved["rest"]
    assert rest["network_mode"] == "service:router" and rest["profiles"] == ["secure"]
    for name, identity in (("planner", "planner"), ("solver-1", "solver"), ("solver-2", "solver"),
                           ("gainmap", "gainmap"), ("web", "web")):
        env = resolved[name]["environment"]
        assert env["SCOTT_DT_CONNECT"] == "tls/router:7447"
        assert env["SCOTT_DT_ZENOH_CONFIG"] == "/etc/scott-dt/pki/zenoh-compose.json5"
        mounts = {v["target"]: v["source"] for v in resolved[name]["volumes"]}
        assert mounts["/etc/scott-dt/pki"] == f"pki-{identity}"  # its own identity's volume, nobody else's
    # the solvers carry the names the rules grant their own keys to (deploy/secure/acl.py)
    assert [resolved[f"solver-{k}"]["environment"]["SCOTT_DT_INSTANCE"] for k in (1, 2)] == list(SOLVER_INSTANCES)
    keys = resolved["keys"]
    assert any(v["source"] == str(tmp_path / "pki") for v in keys["volumes"])


def test_compose_shares_one_service_key_and_keeps_rest_on_loopback_in_every_profile():
    done = compose_config(compose.COMPOSE_FILE, "--profile", "cloud")
    resolved = yaml.safe_load(done.stdout)["services"]
    assert resolved["keys"]["command"] == ["python", "-m", "deploy.secure.install"]
    key_file = resolved["keys"]["environment"]["SCOTT_DT_SERVICE_KEY_FILE"]
    for name, s in resolved.items():
        if name in ("keys", "router", "rest"):
            continue
        assert s["environment"]["SCOTT_DT_SERVICE_KEY_FILE"] == key_file, name
        assert any(v["source"] == "service-key" for v in s["volumes"]), name
        assert s["depends_on"]["keys"]["condition"] == "service_completed_successfully"
        assert s["environment"]["SCOTT_DT_ZENOH_CONFIG"] == ""  # the plain profile: no TLS config
    (rest,) = [p for p in resolved["router"]["ports"] if p["target"] == 8000]
    assert rest["host_ip"] == "127.0.0.1"


def test_install_copies_only_the_mounted_identities_with_private_keys(pki, tmp_path):
    (tmp_path / "planner").mkdir()
    import os
    assert install_identities(pki.root, tmp_path, os.getuid(), os.getgid()) == ["planner"]
    assert sorted(p.name for p in (tmp_path / "planner").iterdir()) == sorted(
        p.name for p in (pki.root / "planner").iterdir())
    assert oct(stat.S_IMODE((tmp_path / "planner" / "key.pem").stat().st_mode)) == "0o600"


def test_the_secure_launcher_gives_each_child_its_identity_and_tls(tmp_path):
    up = Launcher("lab", "tcp/127.0.0.1:7447", tmp_path / "logs", secure=True)
    assert up.listen == "tls/127.0.0.1:7447" and up.connect == "tls/127.0.0.1:7447"
    for child in up.children:
        assert child.env["SCOTT_DT_ZENOH_CONFIG"] == str(up.pki.config(child.spec.name))
        assert child.env["SCOTT_DT_CONNECT"] == "tls/127.0.0.1:7447"
    assert up.children[0].env["SCOTT_DT_LISTEN"] == "tls/127.0.0.1:7447"
    acl = json.loads(up.pki.config("router").read_text().split("\n", 1)[1])["access_control"]
    solvers = [c.instance for c in up.children if c.spec.name == "solver"]
    assert allowed(acl, "solver", "declare_queryable", f"dt/lab/solve/*/@{solvers[-1]}")


def test_the_plain_launcher_is_unchanged_and_keeps_the_api_key_to_the_vlm(tmp_path, monkeypatch):
    monkeypatch.setenv("SCOTT_VLM_API_KEY", "sk-not-for-the-planner")
    up = Launcher("lab", "tcp/127.0.0.1:7447", tmp_path / "logs")
    assert up.pki is None and up.listen == "tcp/127.0.0.1:7447" and up.zenoh_file is None
    for child in up.children:
        assert ("SCOTT_VLM_API_KEY" in child.env) == (child.spec.name == "vlm"), child.instance
        assert child.env["SCOTT_DT_CONNECT"] == "tcp/127.0.0.1:7447"
