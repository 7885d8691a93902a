"""The commissioning page in a real browser (Debian's chromium through Playwright) and /metrics
through prometheus-client's parser, against the real dockd fed the both-legs capture.

Run by .ci/run after the cargo tests:
    target/ci-venv/bin/python -m pytest tests/browser
It needs the debug builds of dockd and fake-scanner (`cargo build -p dockd -p fake-scanner`);
DOCKD_BIN / FAKE_SCANNER_BIN point at others. The screenshot goes to
target/ci-artifacts/commissioning.png (CARGO_TARGET_DIR is honoured).
"""

import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright
from prometheus_client.openmetrics.parser import text_string_to_metric_families

ROOT = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
CHROMIUM = "/usr/bin/chromium"
# Every wait below is bounded by this.
DEADLINE_S = 30


def free_port(kind=socket.SOCK_STREAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def binary(env, name):
    path = Path(os.environ.get(env, TARGET / "debug" / name))
    assert path.exists(), f"{path} missing: run `cargo build -p dockd -p fake-scanner` first"
    return str(path)


class Api:
    """A JSON-RPC client on one TCP connection (newline-delimited)."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.file = self.sock.makefile("rb")
        self.id = 0

    def call(self, method, params=None):
        self.id += 1
        req = {"jsonrpc": "2.0", "method": method, "id": self.id}
        if params is not None:
            req["params"] = params
        self.sock.sendall(json.dumps(req).encode() + b"\n")
        reply = json.loads(self.file.readline())
        assert "result" in reply, reply
        return reply["result"]

    def close(self):
        self.file.close()
        self.sock.close()


def wait_for(what, check, timeout=DEADLINE_S):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def daemon():
    api_port, http_port, udp_port = free_port(), free_port(), free_port(socket.SOCK_DGRAM)
    text = (ROOT / "fixtures/both-legs/dockd.toml").read_text()
    text = text.replace('listen = "127.0.0.1:7070"', f'listen = "127.0.0.1:{api_port}"', 1)
    text = text.replace('listen = "127.0.0.1:6060"', f'listen = "127.0.0.1:{udp_port}"', 1)
    text = text.replace("[codes]", f'[http]\nlisten = "127.0.0.1:{http_port}"\n\n[codes]', 1)
    work = Path(tempfile.mkdtemp(prefix="dockd-browser-"))
    (work / "dockd.toml").write_text(text)
    log = open(work / "dockd.log", "wb")
    dockd = subprocess.Popen(
        [binary("DOCKD_BIN", "dockd"), "--config", str(work / "dockd.toml")],
        stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "RUST_LOG": "info"},
    )
    try:
        def connects():
            try:
                return Api(api_port)
            except OSError:
                assert dockd.poll() is None, (work / "dockd.log").read_text()
                return None
        api = wait_for("dockd's API", connects)
        replay = subprocess.Popen(
            [binary("FAKE_SCANNER_BIN", "fake-scanner"), "replay",
             str(ROOT / "fixtures/both-legs/capture.pcap"),
             "--to", f"127.0.0.1:{udp_port}", "--loop", "1000"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        try:
            wait_for("a detection of AS1",
                     lambda: any(s["station"] == "AS1" for s in api.call("stations")["stations"]))
            yield {"api": api, "http": f"http://127.0.0.1:{http_port}", "replay": replay,
                   "work": work}
        finally:
            replay.kill()
            replay.wait()
            api.close()
    finally:
        dockd.terminate()
        dockd.wait(timeout=10)
        log.close()
        shutil.rmtree(work, ignore_errors=True)


def launch(p, user_data_dir):
    return p.chromium.launch_persistent_context(
        user_data_dir,
        executable_path=CHROMIUM,
        headless=True,
        args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--no-first-run"],
        viewport={"width": 1280, "height": 800},
    )


def field(page, name):
    el = page.locator(f'[data-station="AS1"][data-field="{name}"]')
    return float(el.get_attribute("data-value"))


def test_page_shows_the_apis_correction_live_and_draws_the_scan(daemon):
    errors = []
    with sync_playwright() as p, tempfile.TemporaryDirectory(prefix="dockd-chromium-") as profile:
        browser = launch(p, profile)
        try:
            page = browser.new_page()
            page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
            page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
            page.goto(daemon["http"] + "/", timeout=DEADLINE_S * 1000)
            page.wait_for_selector('[data-station="AS1"][data-field="dx"]', timeout=DEADLINE_S * 1000)

            # As soon as it draws, the state line says live (not "connecting…" until the
            # frame rate is known, 2 s later).
            conn = page.locator("#conn").inner_text()
            assert conn.startswith("live: "), conn
            assert "connecting" not in conn, conn

            # The correction's numbers are labelled as the correction, with each sign's way.
            label = page.locator('[data-station="AS1"][data-label="correction"]').inner_text()
            assert "Correction" in label and "docking pose" in label, label
            side = page.locator("#stations").inner_text()
            for way in ("+ forward", "+ to the left", "+ counter-clockwise"):
                assert way in side, (way, side)

            # The page's numbers are the API's (both move a little scan to scan; 2 mm / 2 mrad).
            shown = {k: field(page, k) for k in ("dx", "dy", "dyaw")}
            api = next(s for s in daemon["api"].call("stations")["stations"] if s["station"] == "AS1")
            corr = api["correction"]
            assert abs(shown["dx"] - corr["dx"]) <= 0.002, (shown, corr)
            assert abs(shown["dy"] - corr["dy"]) <= 0.002, (shown, corr)
            assert abs(shown["dyaw"] - corr["dyaw"]) <= 0.002, (shown, corr)

            # The values update: the scan number shown changes.
            first = field(page, "scan")
            wait_for("the page's scan number to change", lambda: field(page, "scan") != first)

            # The scan is drawn: the first canvas has many non-white pixels.
            inked = page.evaluate("""() => {
                const c = document.querySelector('canvas');
                const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                let n = 0;
                for (let i = 0; i < d.length; i += 4) if (d[i] < 240 || d[i+1] < 240 || d[i+2] < 240) n++;
                return n;
            }""")
            assert inked > 500, f"only {inked} drawn pixels"

            # Pan and zoom change the drawing without errors.
            box = page.locator("canvas").first.bounding_box()
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.mouse.wheel(0, -300)
            page.mouse.down()
            page.mouse.move(box["x"] + box["width"] / 2 + 40, box["y"] + box["height"] / 2 + 20)
            page.mouse.up()

            # Frames come at 5 Hz or more: count them for 2 s.
            rate = page.evaluate("""() => new Promise(done => {
                const es = new EventSource('events'); let n = 0;
                es.onmessage = () => n++;
                setTimeout(() => { es.close(); done(n / 2); }, 2000);
            })""")
            assert rate >= 5, f"{rate} frames/s"

            out = TARGET / "ci-artifacts" / "commissioning.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            page.locator("canvas").first.dblclick()
            page.wait_for_timeout(300)
            page.screenshot(path=str(out))
            print(f"screenshot: {out}")
        finally:
            browser.close()
    assert not errors, errors


def first_frame(page):
    """The first frame a new /events client gets."""
    return page.evaluate("""() => new Promise(done => {
        const es = new EventSource('events');
        es.onmessage = ev => { es.close(); done(JSON.parse(ev.data)); };
    })""")


def test_a_new_page_gets_a_current_first_frame(daemon):
    """Nothing is built while no page is open: a page opened later starts from a frame built
    after it connected, not from the one a page closed earlier left behind."""
    with sync_playwright() as p, tempfile.TemporaryDirectory(prefix="dockd-chromium-") as profile:
        browser = launch(p, profile)
        try:
            page = browser.new_page()
            # A document of the same origin that opens no stream of its own (a 404), so that
            # the only /events clients are the ones opened here.
            page.goto(daemon["http"] + "/no-such-page", timeout=DEADLINE_S * 1000)
            old = first_frame(page)
            # Its stream is closed: nothing is built for a second.
            time.sleep(1.0)
            before = daemon["api"].call("status")["uptime_s"]
            new = first_frame(page)
            assert new["status"]["uptime_s"] >= before, (old["frame"], new["frame"], before)
            assert new["frame"] > old["frame"], (old["frame"], new["frame"])
        finally:
            browser.close()


def scrape(url):
    with urllib.request.urlopen(url + "/metrics", timeout=5) as r:
        assert r.headers["Content-Type"].startswith("application/openmetrics-text"), r.headers
        return r.read().decode()


def test_metrics_parse_and_agree_with_status(daemon):
    # Stop the scanner so that the counters stand still between the scrape and `status`.
    daemon["replay"].kill()
    daemon["replay"].wait()
    time.sleep(0.5)
    families = {f.name: f for f in text_string_to_metric_families(scrape(daemon["http"]))}
    status = daemon["api"].call("status")

    def sample(family, suffix, **labels):
        f = families[family]
        for s in f.samples:
            if s.name == family + suffix and all(s.labels.get(k) == v for k, v in labels.items()):
                return s.value
        raise AssertionError(f"no {family}{suffix} {labels} in {f.samples}")

    assert families["dockd_build"].type == "info"
    assert sample("dockd_build", "_info", version=status["version"]) == 1
    front = status["scanners"][0]
    for family, key in [("dockd_datagrams", "datagrams"), ("dockd_scans", "scans"),
                        ("dockd_rejected_source_datagrams", "rejected_source"),
                        ("dockd_malformed_datagrams", "malformed"),
                        ("dockd_incomplete_scans", "incomplete"),
                        ("dockd_dropped_scans", "dropped"),
                        ("dockd_scanner_detections", "detections")]:
        assert families[family].type == "counter", family
        assert sample(family, "_total", scanner=front["name"]) == front[key], (family, front)
    assert front["scans"] > 0
    assert sample("dockd_pipeline_latency_seconds", "_count", scanner="front") == front["scans"] - front["dropped"] - front["pipeline_errors"]
    assert sample("dockd_api_lost_notifications", "_total") == status["api"]["lost_notifications"]
    assert sample("dockd_api_clients", "") == status["api"]["clients"]
    assert sample("dockd_detections", "_total", station="AS1") >= 1
    assert sample("dockd_station_age_seconds", "", station="AS1") >= 0.5
    corr = next(s for s in daemon["api"].call("stations")["stations"] if s["station"] == "AS1")["correction"]
    assert abs(sample("dockd_correction_dx_meters", "", station="AS1") - corr["dx"]) < 1e-9
    assert abs(sample("dockd_correction_dyaw_radians", "", station="AS1") - corr["dyaw"]) < 1e-9
    assert "http" in status and status["http"]["requests"] >= 1, status.get("http")
