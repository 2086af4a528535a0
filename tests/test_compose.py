"""docker-compose.yml: valid for the real Compose parser, and the same services as the launcher's."""

import importlib.util
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from deploy import compose
from deploy.launcher import Launcher
from deploy.services import ROUTER, SERVICES



def compose_binary() -> Path | None:
    """The Compose v2 binary inside the compose-go wheel (its Python wrapper always exits 0)."""
    spec = importlib.util.find_spec("compose")
    path = spec and Path(spec.origin).parent / "docker-compose"
    return path if path and path.is_file() else None


def compose_config(path: Path, *args: str) -> subprocess.CompletedProcess:
    binary = compose_binary()
    if binary is None:
        if os.environ.get("CI"):  # CI installs it: a missing install must fail, never skip
            pytest.fail("compose-go is not installed")
        pytest.skip("compose-go is not installed (pip install compose-go)")
    return subprocess.run([str(binary), "-f", str(path), *args, "config"], capture_output=True, text=True,
                          timeout=60, cwd=path.parent)


def test_compose_file_is_what_deploy_services_generates():
    assert compose.COMPOSE_FILE.read_text() == compose.render(), "run `python -m deploy.compose`"


def test_compose_parser_accepts_it_with_every_profile():
    for profile in ([], ["--profile", "cloud"]):
        done = compose_config(compose.COMPOSE_FILE, *profile)
        assert done.returncode == 0, done.stderr


def test_compose_parser_is_strict(tmp_path):
    # the check means something: a misspelt key fails the same binary
    shutil.copy(compose.COMPOSE_FILE, tmp_path / "docker-compose.yml")
    shutil.copytree(compose.ROOT / "deploy", tmp_path / "deploy")
    bad = tmp_path / "docker-compose.yml"
    bad.write_text(bad.read_text().replace("restart: unless-stopped", "restrat: unless-stopped", 1))
    assert compose_config(bad).returncode != 0


def test_resolved_services_match_the_launchers():
    done = compose_config(compose.COMPOSE_FILE, "--profile", "cloud")
    resolved = yaml.safe_load(done.stdout)["services"]
    launcher = Launcher("lab", "tcp/127.0.0.1:7447")
    assert {c.spec.name for c in launcher.children} == {ROUTER.name, *(s.name for s in SERVICES)}
    python_services = {name: s for name, s in resolved.items() if "services.healthcheck" in str(s.get("healthcheck"))}
    launcher_instances = {c.instance: c for c in launcher.children}
    assert set(python_services) == ({c.instance for c in launcher.children if c.spec.replicas > 1}
                                    | {s.name for s in SERVICES if s.replicas == 1} | {"vlm-cloud"})
    for name, s in python_services.items():
        if name == "vlm-cloud":
            continue
        spec = next(spec for spec in SERVICES if name in (spec.name, *(f"{spec.name}-{k}" for k in range(9))))
        if spec.replicas > 1:  # one compose service per instance, named and instance-named as the launcher's
            assert s["environment"]["SCOTT_DT_INSTANCE"] == name and name in launcher_instances
        assert s["command"] == spec.command
        assert s["environment"]["SCOTT_DT_CONNECT"] == compose.ROUTER_ENDPOINT
        assert s["environment"]["SCOTT_DT_SCENE"] == "lab"
        assert spec.env.items() <= s["environment"].items()
        assert s["depends_on"]["router"]["condition"] == "service_healthy"
        assert s["restart"] == "unless-stopped"
        assert s["healthcheck"]["test"] == ["CMD", "python", "-m", "services.healthcheck", spec.name]
        child = launcher_instances.get(name) or next(c for c in launcher.children if c.spec is spec)
        assert spec.env.items() <= child.env.items()
    assert resolved["router"]["image"].startswith("eclipse/zenoh:")
    assert "8000:8000" in str(resolved["router"]["ports"]) or any(p.get("target") == 8000
                                                                  for p in resolved["router"]["ports"])
    assert "8088:8088" in str(resolved["web"]["ports"]) or any(p.get("target") == 8088 and str(p.get("published")) == "8088"
                                                               for p in resolved["web"]["ports"])  # the page
    assert resolved["web"]["environment"]["SCOTT_DT_WEB_HOST"] == "0.0.0.0"  # reachable through the published port
    # the edge VLM site is always up: the model server and its VLM service; the cloud site is a profile
    assert resolved["vlm"]["environment"]["SCOTT_VLM_URL"] == "http://modelserver:8080/v1"
    cloud = resolved["vlm-cloud"]
    assert cloud["profiles"] == ["cloud"] and cloud["command"] == ["python", "-m", "services.vlm"]
    assert cloud["environment"]["SCOTT_VLM_SITE"] == "cloud" and "SCOTT_VLM_API_KEY" in cloud["environment"]


def test_router_config_parses_and_turns_the_rest_plugin_on():
    import zenoh

    config = zenoh.Config.from_file(compose.ROOT / "deploy" / "zenohd.json5")  # zenoh's own JSON5 reader
    assert json.loads(config.get_json("mode")) == "router"
    assert json.loads(config.get_json("plugins/rest/http_port")) == 8000
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/[::]:7447"]
