"""The audience page in a real browser, on a fresh install: ``kinesics serve`` with no model
(the built-in listeners, trained once per test session into a cache folder of the test's own),
``/?audience=6`` with a fake microphone playing real speech (set-up of test_page.py)."""

from __future__ import annotations

import json
import urllib.request

import pytest

from tests.serve.conftest import start_server
from tests.serve.test_page import (  # noqa: F401 - fixtures used by name
    _changed,
    _shot,
    _stop,
    browser,
    mic_page,
    mic_wav,
    pw,
)

N = 6


@pytest.fixture(scope="module")
def builtin_server(builtin_cache, tmp_path_factory):
    """``kinesics serve --port 0`` (no MODEL) with XDG_CACHE_HOME on the session's cache."""
    proc, url, log = start_server(None, tmp_path_factory.mktemp("serve-builtin"),
                                  env={"XDG_CACHE_HOME": str(builtin_cache)})
    yield proc, url, log
    _stop(proc)


def _health(url: str) -> dict:
    with urllib.request.urlopen(url + "/healthz", timeout=10) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def audience_page(browser, builtin_server, tmp_path_factory):  # noqa: F811
    _, url, _ = builtin_server
    with mic_page(browser, url + f"/?audience={N}", "() => kinesics.frames.every((f) => f >= 30)",
                  30000, tmp_path_factory) as (page, errors):
        yield page, url, errors


def test_six_characters_are_drawn_and_move_and_healthz_counts_six(audience_page):
    page, url, errors = audience_page
    assert page.evaluate("kinesics.renderer") == "webgl"
    room = page.locator("#room")
    a = _shot(room, page.shots / "audience-1.png")
    page.wait_for_timeout(1500)
    b = _shot(room, page.shots / "audience-2.png")
    assert _changed(a, b) > 0.002, "the audience did not move in 1.5 s of speech"
    st = page.evaluate("({f: kinesics.frames, m: kinesics.moved, n: kinesics.headers.length,"
                       " models: kinesics.headers.map((h) => h.model),"
                       " seeds: kinesics.headers.map((h) => h.seed),"
                       " sessions: kinesics.headers.map((h) => h.session),"
                       " seats: kinesics.room.seats.length})")
    assert st["n"] == N and st["seats"] == N
    assert all(f >= 30 for f in st["f"])
    assert all(m >= 10 for m in st["m"]), st["m"]  # every character's pose changes
    # the built-in listeners in turn, each character a session of its own with its own seed
    assert st["models"] == ["interested", "bored", "irritable"] * 2
    assert st["seeds"] == list(range(N)) and len(set(st["sessions"])) == N
    h = _health(url)
    assert h["sessions"] == N and h["session_modes"] == {"audience": N}
    assert "built-in listeners" in h["origin"]
    assert not errors, errors


def test_every_character_is_in_view_and_has_a_face(audience_page):
    page, _, _ = audience_page
    # every joint of every character projects inside the canvas
    out = page.evaluate("""() => {
      const room = kinesics.room, cam = room.camera, V = room.THREE.Vector3, bad = [];
      for (const seat of room.seats) {
        for (const m of seat.body.meshes) {
          const v = m.getWorldPosition(new V()).project(cam);
          if (Math.abs(v.x) > 1 || Math.abs(v.y) > 1) bad.push([seat.index, v.x, v.y]);
        }
      }
      return bad;
    }""")
    assert out == []
    # the nose sits in front of the head, on the side the character faces (towards the camera)
    d = page.evaluate("""() => kinesics.room.seats.map((s) => {
      const V = kinesics.room.THREE.Vector3;
      const head = s.body.headMesh.getWorldPosition(new V());
      const nose = s.body.face[2].mesh.getWorldPosition(new V());
      return [nose.z - head.z, head.distanceTo(nose) / s.body.headRadius * s.body.height];
    })""")
    assert all(dz > 0 for dz, _ in d), d  # towards the speaker (+z)


def test_numbers_are_formatted_for_people(audience_page):
    page, _, _ = audience_page
    got = page.evaluate("""async () => {
      const v = await import('/static/viewer.js');
      return [23.999808001535985, 30, 29.97002997, 59.94, 120.0004].map(v.formatFps);
    }""")
    assert got == ["24", "30", "29.97", "59.94", "120"]
    assert "30 fps" in page.locator("#status").inner_text()


def test_a_press_goes_to_the_selected_character_or_to_all(audience_page, builtin_server):
    page, url, _ = audience_page
    _, _, log = builtin_server
    page.select_option("#target", "4")
    page.click("#good")
    page.wait_for_function("() => kinesics.acks.length >= 1", timeout=10000)
    acks = page.evaluate("kinesics.acks")
    assert [a["character"] for a in acks] == [4]
    page.select_option("#target", "all")
    page.click("#bad")
    page.wait_for_function(f"() => kinesics.acks.length >= {1 + N}", timeout=10000)
    acks = page.evaluate("kinesics.acks")
    assert sorted(a["character"] for a in acks[1:]) == list(range(N))
    assert {a["label"] for a in acks[1:]} == {"bad"}
    # each press is logged in its own model's feedback log
    logs = sorted(log.parent.glob("feedback.*.jsonl"))
    assert [p.name.split(".")[1] for p in logs] == ["0-interested", "1-bored", "2-irritable"]
    lines = [json.loads(x) for p in logs for x in p.read_text().splitlines()]
    assert sum(r["type"] == "press" for r in lines) == 1 + N


def test_generate_html_exports_an_audience(browser, interest_model, builtin_cache,  # noqa: F811
                                           speech_wav, tmp_path):
    """``generate MODEL AUDIO --html --audience 4 --audience-model B``: one room of four,
    character i playing model i mod 2 with seed i; each one's poses move."""
    from kinesics.cli import main

    _, model = interest_model
    bored = next((builtin_cache / "kinesics").glob("listeners-*/bored.kin"))
    page_path = tmp_path / "aud.html"
    assert main(["generate", str(model), str(speech_wav), "--out", str(tmp_path / "o.bvh"),
                 "--html", str(page_path), "--audience", "4", "--audience-model",
                 str(bored)]) == 0
    page = browser.new_page()
    try:
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(page_path.as_uri())
        page.wait_for_function("() => window.kinesics && kinesics.frame === 0", timeout=20000)
        st = page.evaluate("({n: kinesics.characters, seats: kinesics.figure.seats.length,"
                           " models: kinesics.header.audience.map((h) => h.model),"
                           " seeds: kinesics.header.audience.map((h) => h.seed)})")
        assert st["n"] == 4 and st["seats"] == 4
        assert st["models"] == ["interest.kin", "bored.kin"] * 2 and st["seeds"] == [0, 1, 2, 3]
        fig = page.locator("#figure")
        a = _shot(fig, tmp_path / "aud-1.png")
        page.click("#play")
        page.wait_for_function("() => kinesics.frame >= 45", timeout=10000)
        b = _shot(fig, tmp_path / "aud-2.png")
        assert _changed(a, b) > 0.002, "the exported audience did not move"
        assert not errors, errors
    finally:
        page.close()
