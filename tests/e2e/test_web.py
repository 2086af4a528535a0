"""The twin in a real browser: Debian's chromium, headless, driven by selenium against the launcher's system
(every service of deploy/services.py, the web service among them).  What the page shows is read from its
DOM and its canvas, and from screenshots (tests/e2e/browser.py).  The web service attacked without a
browser: tests/e2e/test_web_attacks.py."""

import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from common import keys, schemas
from common.scenarios import PAPER_SCENARIOS
from deploy.launcher import free_port
from tests.e2e.browser import (canvas_pixel, chromium, click_map, count_pixels, job_row, rows, screenshot, set_field,
                               submit, until)
from tests.e2e.conftest import ROOT, cli

P1 = PAPER_SCENARIOS["path1"]
SMALL = {"n_areas": "2", "max_rounds": "1", "max_coarse": "4"}  # few model calls: CI time, not quality


@pytest.fixture(scope="module")
def browser_factory():
    new, opened = chromium(), []

    def open_browser():
        opened.append(new())
        return opened[-1]

    yield open_browser
    for b in opened:
        b.quit()


@pytest.fixture(scope="module")
def page(system, browser_factory):
    b = browser_factory()
    b.get(system.web_url)
    until(b, "return twin.state.map && document.querySelectorAll('#services li').length > 10", 20, "map and services")
    return b


@pytest.fixture(scope="module")
def planned(page, client):
    """Path 1 planned from the page: start and goal clicked on the map, G and the method from the form."""
    click_map(page, *P1.start)
    click_map(page, *P1.goal)
    start, goal = (page.execute_script(f"return document.querySelector('#plan-form [name={n}]').value")
                   for n in ("start", "goal"))
    for text, want in ((start, P1.start), (goal, P1.goal)):
        assert np.allclose([float(v) for v in text.split(",")], want, atol=0.03), (text, want)
    set_field(page, "#plan-form [name=threshold]", str(P1.threshold))
    set_field(page, "#plan-form [name=method]", "dpwastar")
    submit(page, "plan-form")
    job = until(page, "return twin.selected", 10, "the new job selected")
    until(page, f"return document.querySelector('#jobs li[data-job=\"{job}\"][data-state=done]')", 60, "the job done")
    return job, client.get_one(keys.job("lab", job, "result"))


def test_a_plan_from_the_form_draws_its_path_and_result(page, planned):
    job, msg = planned
    r = msg["result"]
    assert msg["state"] == "done" and r["method"] == "dpwastar" and r["feasible"] and r["threshold"] == P1.threshold
    row = job_row(page, job)
    assert int(row["pathPoints"]) == len(r["path"]) and f"{r['length']:.3f} m" in row["text"]
    # the canvas: the path's colour at its middle waypoint, the map's colour far from it
    colour, pixel = page.execute_script("""
        const id = arguments[0], v = twin.view(id), n = twin.hello.path_rgb.length, k = [...twin.jobs.keys()].indexOf(id) % n;
        const mid = v.path[Math.floor(v.path.length / 2)], [u, w] = twin.frame.px(mid[0], mid[1]);
        const c = document.getElementById('map'), s = c.width / c.clientWidth;
        return [twin.hello.path_rgb[k], [...c.getContext('2d').getImageData(Math.round(u * s), Math.round(w * s), 1, 1).data].slice(0, 3)];
    """, job)
    assert pixel == colour
    png = urllib.request.urlopen(f"{page.current_url}api/heatmap.png?width=640&job={job}", timeout=10).read()
    assert png.startswith(b"\x89PNG") and cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).shape[1] == 640
    img = screenshot(page, "plan")
    assert (np.all(img == colour[::-1], axis=2)).sum() > 500  # the path, in the screenshot too (BGR)


def test_a_robot_driven_from_the_page_moves_live_then_ends_with_its_experienced_gain(page, planned, client):
    job, msg = planned
    set_field(page, "#drive-form [name=job]", job)
    submit(page, "drive-form")  # real time (the default): the robot moves at its own speed
    until(page, "return document.querySelector('#robots li[data-robot=r1]').dataset.t > 0.5", 20, "r1 moving")
    n0, t0 = page.execute_script("return twin.stats.count.pose || 0"), time.monotonic()
    xy0 = [(r["x"], r["y"]) for r in rows(page, "#robots li") if r["robot"] == "r1"][0]
    time.sleep(3)
    n1, t1 = page.execute_script("return twin.stats.count.pose || 0"), time.monotonic()
    rate = (n1 - n0) / (t1 - t0)
    print(f"poses reaching the page: {rate:.1f}/s")
    assert rate >= 8.0  # the simulator's 10 Hz, live
    r1 = [r for r in rows(page, "#robots li") if r["robot"] == "r1"][0]
    assert (r1["x"], r1["y"]) != xy0 and int(r1["trail"]) >= 30
    screenshot(page, "driving")
    drive = until(page, "const d = document.querySelector('#jobs li[data-kind=drive][data-state=running]');"
                  "return d && d.dataset.job", 5, "the running drive")
    page.execute_script("document.querySelector(arguments[0]).click()",  # the list redraws: no stale handle
                        f'#jobs li[data-job="{drive}"] button.cancel')  # cancel from the page
    until(page, f"return document.querySelector('#jobs li[data-job=\"{drive}\"][data-state=cancelled]')", 10,
          "the drive cancelled")
    page.execute_script("document.querySelector('#drive-form [name=realtime]').checked = false")
    n0, t0 = page.execute_script("return twin.stats.count.pose || 0"), time.monotonic()
    submit(page, "drive-form")  # as fast as the simulator goes
    done = until(page, "const d = document.querySelector('#jobs li[data-kind=drive][data-state=done]');"
                 "return d && d.dataset.job", 60, "the second drive done")
    n1, t1 = page.execute_script("return twin.stats.count.pose || 0"), time.monotonic()
    print(f"a drive as fast as the simulator goes: {n1 - n0} poses reached the page in {t1 - t0:.1f} s")
    result = client.get_one(keys.job_key(keys.drives("lab"), done, "result"))["result"]
    r1 = [r for r in rows(page, "#robots li") if r["robot"] == "r1"][0]
    assert result["reached"] and float(r1["experiencedGain"]) == pytest.approx(result["experienced_gain"])
    assert int(r1["trail"]) == len(result["trajectory"])  # the executed trajectory as the simulator recorded it


def test_scott_from_the_form_shows_its_coarse_path_focus_areas_and_explanations(page, client):
    set_field(page, "#plan-form [name=method]", "scott-dpwastar")
    for name, value in SMALL.items():
        set_field(page, f"#param-fields [name=p-{name}]", value)
    submit(page, "plan-form")
    job = until(page, "const s = twin.selected; return s && twin.view(s).method !== 'dpwastar' && s", 10, "the job")
    until(page, f"return document.querySelector('#jobs li[data-job=\"{job}\"][data-state=done]')", 240, "SCoTT done")
    r = client.get_one(keys.job("lab", job, "result"))["result"]
    areas = r["scott"]["focus"]["areas"]
    assert r["method"] == "scott-dpwastar" and r["scott"]["params"]["n_areas"] == 2 and areas
    assert int(job_row(page, job)["focusAreas"]) == len(areas)
    shown = rows(page, "#focus-areas li")
    assert [int(a["area"]) for a in shown] == [a["index"] for a in areas]
    words = lambda text: " ".join(text.split())  # noqa: E731  (HTML shows a run of white space as one space)
    assert all(words(a["explanation"]) in words(s["text"]) for a, s in zip(areas, shown)), (areas, shown)
    strategy = page.execute_script("return document.querySelector('#explanations .strategy').innerText")
    assert strategy == r["scott"]["coarse"]["strategy"].strip()
    img = screenshot(page, "scott")
    assert img.shape[0] > 800
    layers = {r["layer"]: r["text"] for r in rows(page, "#legend li")}   # every layer drawn is named
    assert {"job", "coarse", "focus"} <= set(layers) and "scott-dpwastar" in " ".join(
        r["text"] for r in rows(page, "#legend li[data-layer=job]"))


def test_a_page_opened_later_shows_the_present(system, browser_factory, planned, page):
    late = browser_factory()
    late.get(system.web_url)
    until(late, "return twin.stats.count.snapshot", 10, "the snapshot")
    assert [r["job"] for r in rows(late, "#jobs li[data-kind=plan]")] == \
        [r["job"] for r in rows(page, "#jobs li[data-kind=plan]")]
    r1 = [r for r in rows(late, "#robots li") if r["robot"] == "r1"][0]
    assert r1["experiencedGain"] and int(r1["trail"]) > 30
    assert late.execute_script("return twin.view(arguments[0]).path.length", planned[0]) == len(planned[1]["result"]["path"])
    screenshot(late, "late")


def test_at_1400_by_900_the_whole_map_shows_with_its_legend_and_static_mode_screenshots(system, browser_factory,
                                                                                      planned):
    """`?static`: one snapshot, no event stream (a headless screenshot does not hang); the map scales to the
    window, its x axis in view; the legend names the planned path."""
    b = browser_factory()
    b.set_window_size(1400, 900)
    b.get(system.web_url + "?static")
    until(b, "return document.body.dataset.ready === 'static'", 20, "the static snapshot drawn")
    assert b.execute_script("return twin.source === undefined && document.getElementById('conn').dataset.state") \
        == "static"
    fits = b.execute_script("const c = document.getElementById('map'), r = c.getBoundingClientRect(), f = twin.frame;"
                            "return [r.bottom, window.innerHeight, f.top + f.ph + 40, c.clientHeight, r.right,"
                            " window.innerWidth]")
    bottom, inner_h, axis_label, canvas_h, right, inner_w = fits
    assert bottom <= inner_h and axis_label <= canvas_h and right <= inner_w, fits   # x axis and its label in view
    job = planned[0]
    assert any(job in r["text"] and r["text"].startswith("dpwastar") for r in rows(b, "#legend li[data-layer=job]"))
    assert screenshot(b, "static-1400x900").shape[0] >= inner_h - 1   # it returns: nothing waits on a stream


def test_a_killed_service_shows_down_and_then_back(system, page):
    os.kill(system.pid("heatmap-1"), signal.SIGKILL)
    t0 = time.monotonic()
    until(page, "return document.querySelector('#services li[data-instance=\"heatmap-1\"][data-alive=false]')", 5,
          "heatmap-1 down")
    down = time.monotonic() - t0
    screenshot(page, "heatmap-down")
    until(page, "return document.querySelector('#services li[data-instance=\"heatmap-1\"][data-alive=true]')", 30,
          "heatmap-1 back (the launcher restarts it)")
    print(f"heatmap-1 down on the page {down * 1e3:.0f} ms after SIGKILL, back {time.monotonic() - t0:.1f} s after")


def test_errors_are_shown_with_their_message(page):
    set_field(page, "#plan-form [name=method]", "dpwastar")
    set_field(page, "#plan-form [name=start]", "-9,-1")
    submit(page, "plan-form")
    err = until(page, "const e = document.querySelector('#errors .error[data-code=off_map]'); return e && e.innerText",
                10, "the error")
    assert "off the map" in err


def test_switching_the_vlm_site_from_the_page(page, client):
    for site in ("cloud", "edge"):
        set_field(page, "#vlm-form [name=site]", site)
        submit(page, "vlm-form")
        until(page, f"return document.querySelector('#vlm-active[data-site={site}]')", 10, f"{site} active")
        assert client.get_one(keys.VLM_CONFIG)["active"] == site


def test_read_only_view_has_no_forms_and_refuses_actions(system, browser_factory, client):
    """...and a view started after jobs lists them (the planner's job listing, `get dt/<scene>/jobs`)."""
    earlier = client.plan("lab", P1.start, P1.goal, P1.threshold, "astar")
    port = free_port()
    env = {**os.environ, "SCOTT_DT_CONNECT": system.connect, "SCOTT_DT_INSTANCE": "web-audience"}
    proc = subprocess.Popen([sys.executable, "-m", "client.cli", "view", "--serve", "--read-only", "--no-browser",
                             "--listen", f"127.0.0.1:{port}"],  # another page, for an audience
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"http://127.0.0.1:{port}/"
        b = browser_factory()
        deadline = time.monotonic() + 30
        while True:
            try:
                b.get(url)
                if b.execute_script("return document.getElementById('map') !== null"):
                    break
            except Exception:
                pass
            assert time.monotonic() < deadline, "the read-only view comes up"
            time.sleep(0.3)
        until(b, "return twin.hello && twin.stats.count.snapshot", 10, "the snapshot")
        assert b.execute_script("return document.querySelector('#plan-form, #drive-form, #vlm-form') === null")
        until(b, f"return document.querySelector('#jobs li[data-job=\"{earlier['job']}\"][data-state=done]')", 20,
              "a job that ended before the view started")
        with urllib.request.urlopen(f"{url}api/state", timeout=5) as r:
            parts = dict(json.loads(r.read())["jobs"])[earlier["job"]]
        assert parts["result"]["result"]["length"] == pytest.approx(earlier["result"]["length"])
        assert parts["progress"]["state"] == "done"
        job = client.plan("lab", P1.start, P1.goal, P1.threshold, "astar")["job"]  # it shows the twin all the same
        until(b, f"return document.querySelector('#jobs li[data-job=\"{job}\"][data-state=done]')", 10, "a new job")
        req = urllib.request.Request(f"{url}api/plan", data=b"{}", headers={"Content-Type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=5)
        assert e.value.code == 403 and json.loads(e.value.read())["error"] == "read_only"
        done = cli(system, "view", "--no-browser", "--read-only")
        assert done.returncode == 0 and done.stdout.splitlines()[0] == url
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)


def test_scott_dt_view_prints_the_systems_page(system):
    done = cli(system, "view", "--no-browser")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[0] == system.web_url
    assert urllib.request.urlopen(system.web_url, timeout=5).status == 200


def test_measurements_the_calibrated_map_its_uncertainty_and_each_replan_live(system, page, client, tmp_path):
    """A batch of measurements and two followed paths of r2, put as the robot service puts them: the page draws the
    dots in their gain's colour, the map calibrated from them, its std on the toggle, the paths and their list."""
    # ten free cells in a row, away from everything drawn so far (paths, r1's trail, the form's pins)
    (x0, y), r = page.execute_script("""
        const m = twin.state.map, drawn = [...(twin.state.robots.r1 || { trail: [] }).trail];
        for (const id of twin.jobs.keys()) drawn.push(...(twin.view(id).path || []));
        for (const n of ["start", "goal"]) if (twin.formPoint(n)) drawn.push(twin.formPoint(n));
        const free = (i, j) => i >= 0 && j >= 0 && i < m.nx && j < m.ny && m.levels[j * m.nx + i] >= 0;
        const far = (x, y) => drawn.every((q) => Math.hypot(x - q[0], y - q[1]) > 0.6);
        for (let j = 2; j < m.ny - 2; j++) for (let i = 2; i < m.nx - 12; i++) {
          let ok = true;
          for (let k = -1; k <= 11 && ok; k++) for (const d of [-1, 0, 1]) ok = ok && free(i + k, j + d) &&
            far(m.origin[0] + (i + k) * m.resolution, m.origin[1] + (j + d) * m.resolution);
          if (ok) return [[m.origin[0] + i * m.resolution, m.origin[1] + j * m.resolution], m.resolution];
        }
        return [[null, null], null];""")
    assert x0 is not None, "a free stretch of the map away from the paths"
    xs = [round(x0 + r * k / 5, 4) for k in range(51)]  # five samples a cell
    batch = schemas.measurements_msg("r2", "e2e", [0.1 * k for k in range(51)], xs, [y] * 51, [-50.0] * 51)
    client.session.put(keys.robot("lab", "r2", "gain"), schemas.encode(batch), encoding=schemas.MSGPACK)
    until(page, "return (twin.state.robots.r2 || {}).measured && twin.state.robots.r2.measured.length === 51", 10,
          "the 51 measurements")
    until(page, "return document.querySelector('#map-source').dataset.calibratedFrom === '51'", 20,
          "the map calibrated from them")
    assert "calibrated from 51 measurements" in page.execute_script("return document.querySelector('#map-source').innerText")
    colour = page.execute_script("""
        const m = twin.state.map, n = m.normalization;
        return m.palette[Math.max(0, Math.min(10, Math.round(10 * (-50 - n.db_min) / (n.db_max - n.db_min))))];""")
    assert canvas_pixel(page, xs[-1], y) == colour  # the newest dot, in the colour of -50 dB on the map's scale
    screenshot(page, "measurements")
    # the uncertainty layer: well known where measured, the prior's std (level 0) over most of the map
    red = page.execute_script("return twin.state.map.palette[0]")
    before = count_pixels(page, red)
    page.execute_script("document.querySelector('#layer-measurements').click(); "
                        "document.querySelector('#layer-uncertainty').click()")
    until(page, "return twin.uncertainty && twin.uncertainty.version === twin.state.map.version", 10, "the std")
    std, known = page.execute_script("""
        const m = twin.state.map, u = twin.uncertainty;
        const n = Math.round((arguments[1] - m.origin[1]) / m.resolution) * m.nx + Math.round((arguments[0] - m.origin[0]) / m.resolution);
        return [u.std[n], m.palette[Math.round(10 * (1 - Math.min(1, u.std[n] / u.sigma)))]];""", xs[25], y)
    until(page, "return document.querySelector('#uncertainty-info').innerText.includes('samples')", 5, "the std's range")
    assert std < 1.0 and canvas_pixel(page, xs[25], y) == known
    after = count_pixels(page, red)
    print(f"pixels in the colour of the prior's std: {before} with the gain drawn, {after} with the std")
    assert after > 5 * before + 10_000
    screenshot(page, "uncertainty")
    page.execute_script("document.querySelector('#layer-measurements').click(); "
                        "document.querySelector('#layer-uncertainty').click()")
    # each path r2 follows: the current one bold and white, the list with why and the surplus
    other = client.plan("lab", PAPER_SCENARIOS["path2"].start, PAPER_SCENARIOS["path2"].goal, 0.0, "astar")
    route = other["result"]["path"]
    first = schemas.robot_path_msg("r2", "e2e", 0.0, "start", route)
    replan = schemas.robot_path_msg("r2", "e2e", 3.5, "map_changed", route[len(route) // 3:], replan=1, surplus=-0.25,
                                    map_version="abc")
    for msg in (first, replan):
        client.session.put(keys.robot("lab", "r2", "path"), schemas.encode(msg), encoding=schemas.MSGPACK)
    until(page, "return document.querySelectorAll('#replans li[data-robot=r2]').length === 2", 10, "both paths listed")
    listed = rows(page, "#replans li[data-robot=r2]")
    assert [(r["replan"], r["why"]) for r in listed] == [("0", "start"), ("1", "map_changed")]
    assert "surplus -0.25" in listed[1]["text"] and "map abc" in listed[1]["text"]
    x, y = page.execute_script("""
        const far = (p, pts) => pts.every((q) => Math.hypot(p[0] - q[0], p[1] - q[1]) > 0.3);
        const r1 = twin.state.robots.r1 || { trail: [] }, r2 = twin.state.robots.r2, cur = r2.paths[r2.paths.length - 1].path;
        return cur.slice(1, -1).find((p) => far(p, r1.trail) && far(p, r2.measured) && far(p, [twin.formPoint('start'), twin.formPoint('goal')].filter(Boolean)));""")
    assert canvas_pixel(page, x, y) == [255, 255, 255]
    screenshot(page, "replans")
    png = tmp_path / "std.png"
    done = cli(system, "map", "uncertainty", "--out", str(png))
    assert done.returncode == 0 and "calibrated from 51 measurements" in done.stderr + done.stdout and png.exists()
    done = cli(system, "map", "reset")  # the twin forgets them: the prior again, and no dots
    assert done.returncode == 0, done.stderr
    until(page, "return document.querySelector('#map-source').dataset.calibratedFrom === '0' && "
          "twin.state.robots.r2.measured.length === 0", 10, "the prior again")


def test_the_page_raised_no_script_error(page):
    errors = [e for e in page.get_log("browser") if e["level"] == "SEVERE" and e.get("source") == "javascript"]
    assert errors == []
