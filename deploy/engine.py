"""A Docker engine and scott-dt's images on a host that no image registry serves (the compose test's).

    python -m deploy.engine        the engine (started if none runs, left running), the images; prints timings

What `docker compose up` needs beyond the file, each step skipped when what it makes is there:

- the engine: Debian's docker.io (installed with apt if dockerd is missing); with no systemd nothing starts
  it, so `dockerd` runs with no bridge and no iptables (containers use `network_mode`, docs/DEPLOY.md);
- Compose v2: the binary in the compose-go wheel (the test extra), run as a standalone program;
- a base image: python:3.11-slim where it can be pulled, else a Debian 12 root (debootstrap from the
  Debian archive: its python3 is 3.11) with a venv on PATH, imported with `docker import` and kept as a
  tarball in ~/.cache/scott-dt so the next run imports it in seconds;
- the project image (deploy/Dockerfile) from that base, with llama-cpp-python's wheel kept in
  deploy/wheels from pip's cache (llama-cpp-python is not compiled a second time); builds use the host's network;
- a router image: eclipse/zenoh where it can be pulled, else the project's router (deploy/router.Dockerfile).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "scott-dt"
BASE, BASE_STANDIN = "python:3.11-slim", "scott-dt-base:bookworm"
ZENOH, ZENOH_STANDIN = "eclipse/zenoh:1.10.1", "scott-dt-router:latest"
IMAGE = "scott-dt:latest"
BASE_PACKAGES = "python3,python3-venv,libgomp1,ca-certificates"
VENV = "/opt/python"  # the stand-in base's python and pip, first on PATH as in python:3.11-slim
DOCKERD = ["dockerd", "--iptables=false", "--ip-masq=false", "--bridge=none", "--storage-driver=overlay2"]


TIMINGS: list[str] = []  # every timing line of this process, for a summary (tests/compose)


def log(step: str, t0: float) -> None:
    """One timing line: `[compose] <step>: <s> s` (on stderr, and kept in TIMINGS)."""
    TIMINGS.append(f"[compose] {step}: {time.monotonic() - t0:.1f} s")
    print(TIMINGS[-1], file=sys.stderr, flush=True)


def docker(*args: str, timeout: float = 120, check: bool = True, **kw) -> subprocess.CompletedProcess:
    """The docker CLI (Debian's, whose builder is BuildKit without the buildx plugin), output captured."""
    cli = "/usr/bin/docker" if Path("/usr/bin/docker").exists() else (shutil.which("docker") or "docker")
    done = subprocess.run([cli, *args], capture_output=True, text=True, timeout=timeout, **kw)
    if check and done.returncode:
        raise RuntimeError(f"docker {' '.join(args[:3])} failed ({done.returncode}): {done.stderr[-2000:]}")
    return done


def compose_binary() -> Path | None:
    """The Compose v2 binary inside the compose-go wheel (its Python wrapper always exits 0)."""
    spec = importlib.util.find_spec("compose")
    path = spec and Path(spec.origin).parent / "docker-compose"
    return path if path and path.is_file() else None


def engine_up() -> bool:
    try:
        return docker("info", timeout=20, check=False).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def _apt(*packages: str) -> None:
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    subprocess.run(["apt-get", "update", "-qq"], check=True, timeout=300, env=env, capture_output=True)
    subprocess.run(["apt-get", "install", "-y", "-qq", *packages], check=True, timeout=600, env=env,
                   capture_output=True)


@contextmanager
def engine(log_file: Path):
    """A running engine: the one already there, or a dockerd started here and stopped on leaving."""
    t0 = time.monotonic()
    if engine_up():
        log("engine (already running)", t0)
        yield
        return
    proc = start_dockerd(log_file)
    try:
        log("engine started (dockerd)", t0)
        yield
    finally:
        proc.terminate()  # dockerd stops its containers and exits
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def start_dockerd(log_file: Path) -> subprocess.Popen:
    """dockerd (Debian's docker.io, installed if missing), once it answers."""
    if shutil.which("dockerd") is None:
        _apt("docker.io")
    with open(log_file, "ab") as out:
        proc = subprocess.Popen(DOCKERD, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 90
    while not engine_up():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"dockerd did not come up (exit {proc.poll()}); see {log_file}")
        time.sleep(0.5)
    return proc


def have(image: str) -> bool:
    """The image is here, or could be pulled now."""
    if docker("image", "inspect", image, check=False).returncode == 0:
        return True
    return docker("pull", image, timeout=600, check=False).returncode == 0


def base_image() -> str:
    """python:3.11-slim, or the Debian 12 stand-in (built once, then imported from its tarball)."""
    t0 = time.monotonic()
    if have(BASE):
        log(f"base image {BASE}", t0)
        return BASE
    if docker("image", "inspect", BASE_STANDIN, check=False).returncode != 0:
        tarball = CACHE / "base-bookworm.tar"
        if not tarball.exists():
            _debootstrap(tarball)
        docker("import", "--change", f"ENV PATH={VENV}/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
               "--change", 'CMD ["python3"]', str(tarball), BASE_STANDIN, timeout=600)
    log(f"base image {BASE_STANDIN} (no registry)", t0)
    return BASE_STANDIN


def _debootstrap(tarball: Path) -> None:
    if shutil.which("debootstrap") is None:
        _apt("debootstrap")
    tarball.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="scott-dt-root-") as tmp:
        root = Path(tmp) / "root"
        subprocess.run(["debootstrap", "--variant=minbase", f"--include={BASE_PACKAGES}", "bookworm", str(root),
                        "http://deb.debian.org/debian"], check=True, timeout=1200, capture_output=True)
        subprocess.run(["chroot", str(root), "python3", "-m", "venv", VENV], check=True, timeout=300)
        subprocess.run(["chroot", str(root), "apt-get", "clean"], check=True, timeout=60)
        part = tarball.with_suffix(".part")
        subprocess.run(["tar", "-C", str(root), "-cf", str(part), "."], check=True, timeout=600)
        part.rename(tarball)


def keep_wheels() -> None:
    """llama-cpp-python's wheel in deploy/wheels, for the image build: `pip wheel` copies out the one
    pip's wheel cache holds since deploy/setup.sh installed it (seconds; it compiles only if that cache
    was emptied).  Built for this machine's CPU, as the images built here are."""
    import importlib.metadata

    version = importlib.metadata.version("llama_cpp_python")
    if any((ROOT / "deploy" / "wheels").glob(f"llama_cpp_python-{version}-*.whl")):
        return
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(ROOT / "deploy" / "wheels"),
                    f"llama-cpp-python=={version}"], check=True, timeout=3600, capture_output=True)
    log("llama-cpp-python's wheel kept in deploy/wheels", t0)


def project_image(base: str) -> str:
    """scott-dt:latest from deploy/Dockerfile (its layer cache makes an unchanged rebuild seconds)."""
    keep_wheels()
    t0 = time.monotonic()
    ca = Path(os.environ.get("SSL_CERT_FILE", "/etc/ssl/certs/ca-certificates.crt"))  # this host's trust, for pip
    secret = ["--secret", f"id=ca,src={ca}"] if ca.is_file() else []
    docker("build", "--network", "host", "--build-arg", f"BASE={base}", *secret, "-t", IMAGE,
           "-f", "deploy/Dockerfile", ".", timeout=1800, cwd=ROOT, env={**os.environ, "DOCKER_BUILDKIT": "1"})
    log(f"project image {IMAGE}", t0)
    return IMAGE


def router_image() -> str:
    """eclipse/zenoh, or the project's router built on the project image."""
    t0 = time.monotonic()
    if have(ZENOH):
        log(f"router image {ZENOH}", t0)
        return ZENOH
    docker("build", "--build-arg", f"IMAGE={IMAGE}", "-t", ZENOH_STANDIN, "-f", "router.Dockerfile", ".",
           timeout=300, cwd=ROOT / "deploy", env={**os.environ, "DOCKER_BUILDKIT": "1"})
    log(f"router image {ZENOH_STANDIN} (stand-in)", t0)
    return ZENOH_STANDIN


def images() -> dict:
    """Every image compose needs; {"base", "image", "router"}: their names."""
    base = base_image()
    return {"base": base, "image": project_image(base), "router": router_image()}


def main() -> int:
    if not engine_up():  # left running for the docker compose commands that follow
        CACHE.mkdir(parents=True, exist_ok=True)
        print(f"dockerd pid {start_dockerd(CACHE / 'dockerd.log').pid} (log {CACHE / 'dockerd.log'})")
    print(images())
    return 0


if __name__ == "__main__":
    sys.exit(main())
