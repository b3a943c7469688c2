"""The live monitor in a real headless browser (Playwright driving Debian's chromium)."""

import json
import threading
import time
import urllib.error
import urllib.request

import pytest

from saa.cli import main
from saa.core.errors import InputError
from saa.io.source import Source, open_source
from saa.onboard.monitor import Monitor
from saa.pipeline.config import PipelineConfig
from saa.runner.job import run

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


class Paced(Source):
    """A flight delivered at its frame rate, as a camera would."""

    def __init__(self, inner: Source) -> None:
        self.inner, self.path, self.meta, self.fps = inner, inner.path, inner.meta, inner.fps
        self.state, self.n_frames, self.skipped = inner.state, inner.n_frames, inner.skipped

    def frame_size(self):
        return self.inner.frame_size()

    def __iter__(self):
        t0 = time.monotonic()
        for k, f in enumerate(self.inner):
            time.sleep(max(0.0, t0 + k / self.fps - time.monotonic()))
            yield f


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("mon") / "fl"
    assert main(["simulate", "--out", str(out), "--size", "320x240", "--duration", "6", "--seed", "3",
                 "--snr", "5"]) == 0
    return out


def _post(url, body, token=None):
    req = urllib.request.Request(url + "control", data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", **({"X-SAA-Token": token} if token else {})})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def test_monitor_in_a_headless_browser(flight, tmp_path):
    from playwright.sync_api import sync_playwright

    mon = Monitor("127.0.0.1:0").start()
    seen_thresholds = []
    box = {}

    def note(frame, r):
        seen_thresholds.append(mon.pipeline.detector.threshold)

    def job():
        box["summary"] = run(Paced(open_source(flight)), tmp_path / "out", PipelineConfig(), progress=False,
                             observers=[mon, note])

    th = threading.Thread(target=job)
    try:
        assert _post(mon.url, {"threshold": 9.0})[0] == 403                     # no token: refused
        assert _post(mon.url, {"threshold": 9.0}, "wrong")[0] == 403
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            page = browser.new_page()
            page.goto(mon.url + f"?token={mon.token}")
            th.start()                                         # the flight starts once the page is up
            page.wait_for_function("Number(document.getElementById('frame').textContent) >= 0", timeout=10000)
            n0 = page.evaluate("window.saaFramesShown")
            f0 = int(page.text_content("#frame"))
            page.wait_for_timeout(1500)
            n1 = page.evaluate("window.saaFramesShown")
            assert n1 - n0 >= 10 and int(page.text_content("#frame")) > f0           # the frame updates
            assert page.evaluate("document.getElementById('view').naturalWidth") == 320
            page.wait_for_function("document.getElementById('alert').dataset.level !== 'none'", timeout=20000)
            assert page.locator("#tracks tbody tr").count() >= 1                     # the declared intruder
            page.fill("#threshold", "7.25")
            page.click("#set-threshold")
            page.wait_for_function("document.getElementById('threshold-now').textContent === '7.250'", timeout=5000)
            assert "accepted from frame" in page.text_content("#control-result")
            browser.close()
    finally:
        if th.is_alive() or th.ident is not None:
            th.join(timeout=60)
        fig = mon.close()
    assert 7.25 in seen_thresholds and seen_thresholds[-1] == 7.25                     # it reached the pipeline
    assert seen_thresholds.index(7.25) > 0 and fig["frames_served"] >= 10


def test_monitor_port_in_use_is_one_line_exit_2(flight, tmp_path, capsys):
    mon = Monitor("127.0.0.1:0").start()
    try:
        with pytest.raises(InputError, match="port in use"):
            Monitor(f"127.0.0.1:{mon.port}").start()
        rc = main(["run", str(flight), "--out", str(tmp_path / "o"), "--monitor", f"127.0.0.1:{mon.port}", "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and "port in use" in err[0]
    finally:
        mon.close()
    assert main(["run", str(flight), "--out", str(tmp_path / "o"), "--monitor", "localhost:http"]) == 2
