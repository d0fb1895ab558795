"""The viewer in a real browser: the live page of ``kinesics serve`` with a fake microphone
playing real speech, and the self-contained file of ``kinesics generate --html``.

Headless Chromium (the Debian package ``chromium``, which ``make venv`` installs with apt-get
when it runs as root) driven by Playwright's Python package through ``executable_path``; no
browser is ever downloaded (never ``playwright install``). Without either, the tests skip and
say why. The fake microphone needs a 16-bit WAV (a 24-bit one gives silence) padded with
silence at its end (``%noloop`` repeats the last block).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from tests.conftest import DATA_SKIP, SPEECH, reactidle_files
from tests.serve.conftest import start_server

pytest.importorskip("uvicorn", reason="the live extra is not installed: pip install "
                                      "'kinesics[live]'")
sync_api = pytest.importorskip("playwright.sync_api",
                               reason="Playwright is not installed: pip install 'kinesics[test]'")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip("the chromium browser is not installed (apt-get install chromium; make venv "
                "does it when run as root)", allow_module_level=True)

SPEECH_WAV = SPEECH / "zeggs" / "067_Speech_2_x_1_0.wav"
SPEECH_S, SILENCE_S = 6.0, 6.0  # the fake microphone: real speech, then silence
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--disable-extensions",
         "--autoplay-policy=no-user-gesture-required"]


def _png(data: bytes) -> np.ndarray:
    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(data), format="png")[..., :3]


def _shot(locator, path: Path) -> np.ndarray:
    """A screenshot of one element, kept as a PNG (to look at when a test fails)."""
    data = locator.screenshot()
    path.write_bytes(data)
    return _png(data)


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels that differ visibly between two screenshots of one element."""
    return float((np.abs(a - b).max(axis=-1) > 0.05).mean())


def _launch(pw, tmp: Path, extra: list[str] = ()):
    try:
        return pw.chromium.launch_persistent_context(
            str(tmp), executable_path=CHROMIUM, headless=True, args=[*FLAGS, *extra],
            viewport={"width": 1200, "height": 700})
    except Exception as exc:  # noqa: BLE001 - a browser that cannot start is a skip, named
        pytest.skip(f"cannot start {CHROMIUM} headless: {str(exc).splitlines()[0]}")


@pytest.fixture(scope="module")
def mic_wav(tmp_path_factory) -> Path:
    """Real speech as a 16-bit fake-microphone file, padded with silence."""
    if not SPEECH_WAV.is_file():
        pytest.skip(DATA_SKIP)
    x, sr = sf.read(SPEECH_WAV, dtype="int16")
    x = np.concatenate([x[:int(SPEECH_S * sr)], np.zeros(int(SILENCE_S * sr), np.int16)])
    out = tmp_path_factory.mktemp("mic") / "mic.wav"
    sf.write(out, x, sr, subtype="PCM_16")
    return out


def _serve(model, d: Path, *extra: str):
    """Start ``kinesics serve MODEL --port 0 ...`` in ``d``: (process, url, feedback log)."""
    return start_server(model, d, *extra)


def _stop(proc) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0


@pytest.fixture(scope="module")
def server(interest_model, tmp_path_factory):
    """``kinesics serve MODEL --port 0`` on loopback: (url, feedback log path)."""
    proc, url, log = _serve(interest_model[1], tmp_path_factory.mktemp("serve"))
    yield url, log
    _stop(proc)


@pytest.fixture(scope="module")
def pw():
    with sync_api.sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(pw, mic_wav, tmp_path_factory):
    """One headless Chromium (fresh profile) whose microphone plays ``mic_wav``."""
    ctx = _launch(pw, tmp_path_factory.mktemp("profile"), [
        "--use-fake-ui-for-media-stream", "--use-fake-device-for-media-stream",
        f"--use-file-for-fake-audio-capture={mic_wav}%noloop"])
    yield ctx
    ctx.close()


@pytest.fixture(scope="module")
def live_page(browser, server, tmp_path_factory):
    """The live page with the fake microphone started: (page, url, feedback log)."""
    url, log = server
    with mic_page(browser, url + "/", "() => window.kinesics.frames >= 20", 20000,
                  tmp_path_factory) as (page, _):
        yield page, url, log


@contextlib.contextmanager
def mic_page(browser, url: str, ready: str, timeout_ms: int, tmp_path_factory):
    """A page at ``url`` with its microphone started and ``ready`` (JS) true: (page, page
    errors so far); it must end without a page error."""
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    page.click("#mic")
    page.wait_for_function(ready, timeout=timeout_ms)
    page.shots = tmp_path_factory.mktemp("shots")
    try:
        yield page, errors
    finally:
        page.close()
    assert not errors, errors


def test_the_page_is_served_offline_with_the_vendored_three_js(server):
    import urllib.request

    url, _ = server
    with urllib.request.urlopen(url + "/", timeout=10) as r:
        html = r.read().decode()
    assert '"protocol": 1' in html and "/static/app.js" in html
    assert not re.search(r"""(src|href)=["']https?://""", html)  # no CDN
    for path in ("/static/app.js", "/static/viewer.js",
                 "/static/vendor/three/three.module.min.js", "/static/vendor/three/LICENSE"):
        with urllib.request.urlopen(url + path, timeout=10) as r:
            assert r.status == 200 and r.read(), path
    with urllib.request.urlopen(url + "/static/vendor/three/LICENSE", timeout=10) as r:
        assert "MIT License" in r.read().decode()


def test_the_character_moves_while_it_listens(live_page):
    page, _, _ = live_page
    fig = page.locator("#figure")
    assert page.evaluate("kinesics.renderer") == "webgl"
    a = _shot(fig, page.shots / "live-1.png")
    page.wait_for_timeout(1500)
    b = _shot(fig, page.shots / "live-2.png")
    assert _changed(a, b) > 0.002, "the figure did not move in 1.5 s of speech"
    st = page.evaluate("({c: kinesics.capture, d: kinesics.dropped,"
                       " n: kinesics.frames, r: kinesics.rendered})")
    assert st["c"] == "MediaStreamTrackProcessor"
    assert st["d"] == 0  # consecutive frames
    assert st["r"] > 10
    assert page.locator("#latency").inner_text().endswith("(audio sent to frame received)")


def test_presses_by_click_and_key_reach_the_log_and_undo_works(live_page):
    page, _, log = live_page
    page.click("#bad")
    page.keyboard.press("1")
    page.wait_for_function("() => kinesics.acks.length >= 2", timeout=10000)
    acks = page.evaluate("kinesics.acks")
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    presses = {r["press"]: r for r in lines if r["type"] == "press"}
    assert [presses[a["press"]]["label"] for a in acks[:2]] == ["bad", "good"]
    page.click("#undo")
    page.wait_for_function("() => kinesics.undone.length >= 1", timeout=10000)
    undone = page.evaluate("kinesics.undone[0].press")
    assert undone == acks[1]["press"]
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    rec = next(r for r in lines if r["type"] == "undo")
    assert rec["press"] == undone
    assert page.locator("#log li.undone").count() == 1


def test_the_chart_follows_the_speech(live_page, interest_model, mic_wav):
    """The features the page received (and charts) are the server's features of the speech
    the microphone heard: they vary while it speaks, intensity falls in the silence after it,
    and they follow the same file's features computed offline."""
    from kinesics.model import load_runtime
    from kinesics.runtime import ListenerSession

    page, _, _ = live_page
    fps = page.evaluate("kinesics.header.fps")
    page.wait_for_function(f"() => kinesics.lastIndex >= {int((SPEECH_S + 4.5) * fps)}",
                           timeout=30000)
    got = page.evaluate("({p: kinesics.pitch, i: kinesics.intensity, k: kinesics.index})")
    idx = np.asarray(got["k"])
    inten = np.asarray(got["i"], dtype=float)
    pitch = np.asarray(got["p"], dtype=float)
    assert idx[0] == 0 and np.all(np.diff(idx) == 1)
    t = idx / fps
    speaking = (t > 1.5) & (t < SPEECH_S)
    silent = t > SPEECH_S + 2.5
    assert np.ptp(inten[speaking]) > 3 and np.ptp(pitch[speaking & (pitch > 0)]) > 5
    assert inten[speaking].mean() > inten[silent].mean() + 10
    # offline: the same file through a session of the same model
    _, model = interest_model
    rt = load_runtime(model)
    x, sr = sf.read(mic_wav, dtype="float64", always_2d=True)
    block = ListenerSession(rt, "value", 0, sample_rate=sr).push_audio_block(x)
    ref = block.features[:, list(rt.feature_names).index("intensity_mean")]
    n = min(len(ref), len(inten))
    lag = max(range(0, 10), key=lambda k: np.corrcoef(inten[k:n], ref[:n - k])[0, 1])
    r = np.corrcoef(inten[lag:n], ref[:n - lag])[0, 1]
    print(f"intensity: correlation {r:.3f} with the offline features at a lag of {lag} frames")
    assert r > 0.97, (r, lag)
    # the chart drew them
    chart = _shot(page.locator("#chart"), page.shots / "chart.png")
    page.screenshot(path=page.shots / "page.png")
    assert (chart.std(axis=-1) > 0.1).mean() > 0.005


def test_the_audioworklet_fallback_streams_the_microphone_too(browser, server):
    url, _ = server
    page = browser.new_page()
    try:
        page.goto(url + "/?capture=worklet")
        page.click("#mic")
        page.wait_for_function("() => kinesics.frames >= 45", timeout=20000)
        st = page.evaluate("({c: kinesics.capture, d: kinesics.dropped})")
        assert st == {"c": "AudioWorklet", "d": 0}
    finally:
        page.close()


def test_watch_mode_follows_the_servers_play_session_and_rates_it(browser, interest_model,
                                                                  mic_wav, tmp_path):
    proc, url, log = _serve(interest_model[1], tmp_path, "--play", str(mic_wav), "--loop")
    page = browser.new_page()
    try:
        page.goto(url + "/?autostart=watch")
        page.wait_for_function("() => kinesics.frames >= 45", timeout=20000)
        assert page.evaluate("kinesics.capture") == "watch"
        before = _shot(page.locator("#figure"), tmp_path / "w0.png")
        page.wait_for_function("n => kinesics.frames >= n", arg=page.evaluate(
            "kinesics.frames") + 45, timeout=20000)
        after = _shot(page.locator("#figure"), tmp_path / "w1.png")
        assert _changed(before, after) > 0.002  # the played file moves the character
        page.keyboard.press("1")
        deadline = time.monotonic() + 10
        presses: list[dict] = []
        while time.monotonic() < deadline and not presses:
            lines = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
            presses = [x for x in lines if x.get("type") == "press"]
            time.sleep(0.1)
        assert presses and presses[0]["label"] == "good"  # the watcher rates the play session
    finally:
        page.close()
        _stop(proc)


def test_play_a_file(browser, server, mic_wav):
    url, _ = server
    page = browser.new_page()
    try:
        page.goto(url + "/")
        page.set_input_files("#file", str(mic_wav))
        page.wait_for_function("() => kinesics.frames >= 45", timeout=20000)
        st = page.evaluate("({c: kinesics.capture, r: kinesics.sampleRate, d: kinesics.dropped,"
                           " s: kinesics.samplesSent})")
        assert st["c"] == "file" and st["d"] == 0 and st["r"] > 0
        assert 1.0 < st["s"] / st["r"] < 6.0  # sent in real time, not all at once
    finally:
        page.close()


def test_the_html_export_opens_and_plays_the_bvh_with_its_audio(browser, interest_model,
                                                                 tmp_path):
    from kinesics.cli import main
    from kinesics.motion.bvh import read_bvh

    _, model = interest_model
    wav = SPEECH_WAV if SPEECH_WAV.is_file() else None
    if wav is None:  # the synthetic speech of the test capture does as well here
        pytest.skip(DATA_SKIP)
    x, sr = sf.read(wav, dtype="int16")
    clip = tmp_path / "clip.wav"
    sf.write(clip, x[:8 * sr], sr, subtype="PCM_16")
    out, page_path = tmp_path / "out.bvh", tmp_path / "out.html"
    assert main(["generate", str(model), str(clip), "--out", str(out), "--html",
                 str(page_path)]) == 0
    text = page_path.read_text()
    assert "<script src=" not in text and not re.search(r"https?://[^\s\"']*\.js", text)
    motion = read_bvh(out)
    page = browser.new_page()
    try:
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.as_uri())
        page.wait_for_function("() => window.kinesics && kinesics.frame === 0", timeout=20000)
        assert page.evaluate("kinesics.frames") == motion.n_frames
        page.wait_for_function("() => kinesics.audio !== null", timeout=10000)
        assert page.evaluate("kinesics.audio.duration") == pytest.approx(8.0, abs=0.05)
        fig = page.locator("#figure")
        a = _shot(fig, tmp_path / "export-1.png")
        page.click("#play")
        page.wait_for_function("() => kinesics.frame >= 45", timeout=10000)
        b = _shot(fig, tmp_path / "export-2.png")
        page.screenshot(path=tmp_path / "export-page.png")
        assert _changed(a, b) > 0.002, "the exported figure did not move"
        page.click("#play")  # pause; then the pose on screen is the BVH's frame, by FK
        i = page.evaluate("kinesics.frame")
        js = np.asarray(page.evaluate("Array.from(kinesics.figure.sk.positions)")).reshape(-1, 3)
        # the BVH's own joint translations equal the offsets on this rig: same FK
        py = motion.global_positions()[i]
        assert np.abs(js - py).max() < 1e-3
        assert not errors, errors
    finally:
        page.close()


def test_the_viewer_draws_the_reactidle_rig_without_doubled_offsets(browser, tmp_path):
    """ReActIdle has translation channels on non-root joints (their values about the OFFSETs):
    the viewer's FK gives Python's positions, with the frames' joint translations and without
    (offsets), so no bone is drawn twice as long (three.js BVHLoader's trap)."""
    from kinesics.motion.bvh import read_bvh
    from kinesics.motion.motion import forward_kinematics
    from kinesics.runtime.session import FrameBlock
    from kinesics.serve.export import render_html
    from kinesics.serve.protocol import encode_frames

    files = reactidle_files()
    if not files:
        pytest.skip(DATA_SKIP)
    m = read_bvh(files[0])
    sk = m.skeleton
    n = 48
    tr, rot = m.translations[:n], m.rotations[:n]
    header = {"fps": m.fps, "skeleton": {
        "names": list(sk.names), "parents": [int(p) for p in sk.parents],
        "offsets": np.asarray(sk.offsets).tolist(),
        "end_sites": {"parents": [int(p) for p in sk.end_site_parents],
                      "offsets": np.asarray(sk.end_site_offsets).tolist()},
        "forward": [0.0, 0.0, 1.0]},
        "features": {"raw": [], "selected": [], "thresholds": [], "combinations": []}}
    zeros = np.zeros(n, dtype=np.int32)
    block = FrameBlock(start=0, fps=m.fps, translations=tr, rotations=rot, edge=zeros,
                       node=zeros, kind=zeros.astype(np.int8), combination=zeros,
                       decision=np.zeros(n, bool))
    results = {}
    for with_t in (True, False):
        frames = b"".join(encode_frames(block, raw_features=False, translations=with_t))
        path = tmp_path / f"rig{int(with_t)}.html"
        path.write_text(render_html(header, frames, None, title="rig", model="-",
                                    audio_name="-", policy="-", seed=0))
        page = browser.new_page()
        page.goto(path.as_uri())
        page.wait_for_function("() => window.kinesics && kinesics.frame === 0",
                               timeout=20000)
        page.evaluate("() => { const s = document.querySelector('#seek'); s.value = '30';"
                      " s.dispatchEvent(new Event('input')); }")
        page.wait_for_function("() => kinesics.frame === 30", timeout=5000)
        results[with_t] = np.asarray(page.evaluate(
            "Array.from(kinesics.figure.sk.positions)")).reshape(-1, 3)
        page.close()
    own = forward_kinematics(sk, tr[30], rot[30])[0]
    offs = np.broadcast_to(sk.offsets, tr[30].shape).copy()
    offs[0] = tr[30, 0]
    fixed = forward_kinematics(sk, offs, rot[30])[0]
    assert np.abs(results[True] - own).max() < 1e-4
    assert np.abs(results[False] - fixed).max() < 1e-4



def test_key_presses_give_the_same_refined_model_as_the_log_the_cli_and_the_api(
        browser, interest_model, tmp_path):
    """Shift+3 (very bad, everywhere) and 2 (bad, in context) at the page: the model the
    server saves on exit is bit-identical to the log replayed by ``kinesics refine --log``
    and to the logged refinements given to the Python API."""
    from kinesics.cli import main
    from kinesics.model import ListenerModel
    from kinesics.serve.feedback import read_feedback_log

    saved = tmp_path / "saved.kin"
    proc, url, log = _serve(interest_model[1], tmp_path, "--save-to", str(saved))
    try:
        page = browser.new_page()
        page.goto(url + "/")
        page.click("#mic")
        page.wait_for_function("() => window.kinesics.frames >= 40", timeout=60000)
        page.keyboard.press("Shift+3")
        page.wait_for_function("() => kinesics.acks.length >= 1", timeout=60000)
        page.keyboard.press("2")
        page.wait_for_function("() => kinesics.acks.length >= 2 && kinesics.values >= 2",
                               timeout=60000)
        acks = page.evaluate("kinesics.acks")
        assert [(a["label"], a["scope"]) for a in acks] == [("very_bad", "everywhere"),
                                                             ("bad", "context")]
        assert "edges changed" in page.locator("#log").inner_text()
        page.close()
    finally:
        proc.send_signal(signal.SIGTERM)  # the server saves the refined model, then exits
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    presses = [r for r in lines if r["type"] == "press"]
    assert [r["refinements"][0]["scope"] for r in presses] == ["everywhere", "context"]
    assert all(r["refinements"][0]["frames"] for r in presses)
    server_model = ListenerModel.load(saved)
    replayed = tmp_path / "replayed.kin"
    assert main(["refine", str(interest_model[1]), "--log", str(log), "--out",
                 str(replayed)]) == 0
    by_cli = ListenerModel.load(replayed)
    by_api = ListenerModel.load(interest_model[1])
    by_api.refine(read_feedback_log(log))
    by_api.polish()
    for other in (by_cli, by_api):
        for name in ("V0_", "V_"):
            assert np.array_equal(getattr(server_model.value_, name),
                                  getattr(other.value_, name)), name
        assert np.array_equal(server_model.value_.forbid_, other.value_.forbid_)
    # "everywhere" edits the motion's edges in every context (forbidden where that leaves a way
    # on, else lowered; which, depends on what was on screen at the press)
    vf = server_model.value_
    assert (vf.V0_ != vf.V0_base_).all(axis=1).any()


def test_beyond_loopback_the_page_works_with_its_token_and_a_foreign_page_cannot_connect(
        browser, interest_model, mic_wav, tmp_path):
    """The tokenized URL the server prints opens a working page (it passes the token on to
    /ws); a page of another origin that opens a WebSocket to the server is refused."""
    import urllib.error
    import urllib.request

    proc, url, _ = _serve(interest_model[1], tmp_path, "--host", "0.0.0.0", "--play",
                          str(mic_wav), "--loop")
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        assert "/?token=" in url
        base = url.split("/?")[0]
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(base + "/", timeout=10)
        assert err.value.code == 403
        page.goto(url + "&autostart=watch")
        page.wait_for_function("() => kinesics.frames >= 45", timeout=20000)
        assert not errors, errors
        foreign = tmp_path / "foreign.html"
        foreign.write_text(
            "<script>window.result = null; const t = new URLSearchParams(location.search)"
            ".get('t'); const ws = new WebSocket(t);"
            "ws.onopen = () => { window.result = 'open'; };"
            "ws.onerror = () => { window.result = 'refused'; };</script>")
        ws_url = url.replace("http://", "ws://").replace("/?token=", "/ws?token=")
        evil = browser.new_page()
        evil.goto(foreign.as_uri() + "?t=" + ws_url)  # even with the token: Origin null
        evil.wait_for_function("() => window.result !== null", timeout=10000)
        assert evil.evaluate("window.result") == "refused"
        evil.close()
    finally:
        page.close()
        _stop(proc)
