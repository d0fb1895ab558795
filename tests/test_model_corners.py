"""Every model that ``fit`` writes loads, compiles and plays: captures built to hit the corners
(no gestures or a gesture every second, one posture, silent or constant audio, a single take,
the shortest takes a graph accepts), with the default settings and the paper's."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.capture.take import load_capture, save_take
from kinesics.errors import GraphError, KinesicsError
from kinesics.model import ListenerModel, TrainSettings, load_runtime
from kinesics.runtime import ListenerSession
from kinesics.synth.figure import idle_motion
from kinesics.synth.speech import synthesize_script

FPS = 30.0
SR = 16000.0


def _speech(seconds: float, seed: int) -> np.ndarray:
    return synthesize_script([("varied", seconds / 2), ("monotonous", seconds / 2)],
                             seed=seed).to_audio().samples


def _capture(folder, n_takes: int, seconds: float, audio: str = "speech", **style):
    folder.mkdir(parents=True)
    for i in range(n_takes):
        m = idle_motion(seconds, FPS, seed=i, **style)
        n = int(round(seconds * SR))
        if audio == "speech":
            x = _speech(seconds, seed=10 + i)[:n]
        elif audio == "silent":
            x = np.zeros(n)
        else:  # constant: one steady tone, the same pitch and loudness throughout
            x = 0.3 * np.sin(2 * np.pi * 150.0 * np.arange(n) / SR)
        save_take(folder, f"take{i}", m, x, SR)
    return load_capture(folder)


CORNERS = {
    "no_gestures": dict(n_takes=2, seconds=20.0, nod_interval_s=0),
    "gesture_every_second": dict(n_takes=2, seconds=20.0, nod_interval_s=1.0),
    "one_posture": dict(n_takes=2, seconds=20.0, posture_interval_s=0, fidget_interval_s=0,
                        nod_interval_s=0, glance_interval_s=0),
    "silent_audio": dict(n_takes=2, seconds=20.0, audio="silent"),
    "constant_audio": dict(n_takes=2, seconds=20.0, audio="constant"),
    "single_take": dict(n_takes=1, seconds=30.0),
}

SETTINGS = {
    "default": TrainSettings(n_codes=20, n_shifts=10),
    "paper": TrainSettings.paper(n_codes=20, n_shifts=10),
}


def _plays(path, model: ListenerModel) -> None:
    """The saved file loads (checked), compiles, and a session plays new speech with it."""
    loaded = ListenerModel.load(path)
    assert loaded.summary()["warnings"] == model.summary()["warnings"]
    runtime = load_runtime(path)
    speech = _speech(6.0, seed=99)
    for policy in ("value", "random"):
        s = ListenerSession(runtime, policy=policy, seed=1, sample_rate=SR)
        block = s.push_audio_block(speech)
        assert len(block) == s.frames_for(len(speech)) > 0
        assert np.all(np.isfinite(block.rotations)) and np.all(np.isfinite(block.translations))
        norms = np.linalg.norm(block.rotations, axis=-1)
        np.testing.assert_allclose(norms, 1.0, atol=1e-6)


@pytest.mark.parametrize("settings", list(SETTINGS))
@pytest.mark.parametrize("corner", list(CORNERS))
def test_every_fitted_model_loads_compiles_and_plays(corner, settings, tmp_path):
    spec = dict(CORNERS[corner])
    cap = _capture(tmp_path / "cap", spec.pop("n_takes"), spec.pop("seconds"),
                   spec.pop("audio", "speech"), **spec)
    if corner == "silent_audio":  # nothing to learn from: refused, saying why
        with pytest.raises(KinesicsError, match="constant over the capture.*holds speech"):
            ListenerModel(SETTINGS[settings]).fit(cap)
        return
    model = ListenerModel(SETTINGS[settings]).fit(cap)
    path = tmp_path / "m.kin"
    model.save(path)
    _plays(path, model)
    g = model.summary()["gestures"]
    if not model.settings.gestures:  # the paper's method has no gesture layer
        assert g is None and load_runtime(path).trigger is None
    elif corner == "no_gestures":
        assert sum(g["found_per_take"].values()) == 0 and not g["trigger_fires"]
        assert "no nods found: the character will not nod" in model.warnings()
        assert load_runtime(path).trigger is None  # no gesture layer to play


@pytest.mark.parametrize("settings", list(SETTINGS))
def test_the_shortest_takes_a_graph_accepts(settings, tmp_path):
    """Shorten two takes until the graph is refused; the shortest accepted one still gives a
    model that loads and plays."""
    for seconds in (4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0):
        cap = _capture(tmp_path / f"cap{seconds:g}", 2, seconds)
        try:
            model = ListenerModel(SETTINGS[settings]).fit(cap)
        except GraphError as exc:
            assert "cycle" in str(exc) or "motion" in str(exc)
            continue
        path = tmp_path / "m.kin"
        model.save(path)
        _plays(path, model)
        return
    pytest.fail("no take length up to 12 s gave a graph")


def test_a_trigger_that_never_fires_is_saved_as_such(tmp_path):
    """The file says 'never fires' as a flag of its own (no out-of-range threshold), and a
    file that claims both a threshold and 'never fires' is refused, naming the field."""
    from kinesics.errors import ModelFileError
    from kinesics.fileio import load_archive, save_archive
    from kinesics.model import MODEL_VERSION

    cap = _capture(tmp_path / "cap", 2, 20.0, nod_interval_s=0)
    model = ListenerModel(SETTINGS["default"]).fit(cap)
    path = tmp_path / "m.kin"
    model.save(path)
    meta, arrays, _ = load_archive(path, "model", (MODEL_VERSION,))
    assert bool(arrays["trig.never_fires"]) and "trig.threshold" not in arrays
    arrays["trig.threshold"] = np.array(2.0)
    bad = tmp_path / "bad.kin"
    save_archive(bad, "model", MODEL_VERSION, meta, arrays)
    with pytest.raises(ModelFileError, match="trig.threshold"):
        ListenerModel.load(bad)



def test_train_reports_gestures_per_take_and_warns_once_when_none(tmp_path, capsys):
    import json

    from kinesics.cli import main

    _capture(tmp_path / "cap", 2, 20.0, nod_interval_s=0)
    out = tmp_path / "m.kin"
    args = ["train", str(tmp_path / "cap"), "--out", str(out), "--codes", "20"]
    assert main(args) == 0
    cap = capsys.readouterr()
    warn = [ln for ln in cap.err.splitlines() if ln.startswith("warning:")]
    assert warn.count("warning: no nods found: the character will not nod") == 1
    assert "nods         0 found (take0 0, take1 0), 0 clips, no trigger" in cap.out
    assert main(["info", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    info = json.loads(cap.out)
    assert info["gestures"]["found_per_take"] == {"take0": 0, "take1": 0}
    assert "no nods found: the character will not nod" in info["warnings"]
    assert "warning: no nods found" in cap.err


def test_a_model_whose_voice_features_do_not_beat_chance_says_so(interest_model, tmp_path,
                                                                 capsys):
    """The warning follows the quantizer's own figures: none when a selected dimension beats
    its chance p95, one (in train's and info's text and JSON) when none does."""
    import json

    from kinesics.cli import main

    model, path = interest_model
    q = model.quantizer_
    assert any(q.mi_[d] > q.chance_p95_[d] for d in q.selected_)
    assert not any("beats chance" in w for w in model.warnings())
    noise = ListenerModel.load(path)
    for d in noise.quantizer_.selected_:
        noise.quantizer_.chance_p95_[d] = noise.quantizer_.mi_[d] + 0.01
    noise.save(tmp_path / "noise.kin")
    assert main(["info", str(tmp_path / "noise.kin"), "--json"]) == 0
    cap = capsys.readouterr()
    (w,) = [w for w in json.loads(cap.out)["warnings"] if "beats chance" in w]
    name = q.names_[q.selected_[0]]
    assert name in w and f"{q.mi_[q.selected_[0]]:.3f} bits" in w
    assert cap.err.count("warning: no selected voice feature beats chance") == 1
