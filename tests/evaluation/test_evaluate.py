"""End to end: cross-validated evaluation of a tiny built-in capture, report files, CLI."""

from __future__ import annotations

import base64
import json
import shutil

import pytest

from kinesics.cli import main
from kinesics.errors import KinesicsError
from kinesics.evaluation import FIGURES, evaluate_capture, format_table, write_report
from kinesics.model import TrainSettings
from kinesics.synth import builtin_scenario

SETTINGS = TrainSettings(n_codes=30, n_shifts=10, seed=0)
#: value must beat random on the share of time in the right posture by at least this much.
#: Measured on this capture (3 takes x 30 s, seeds 0..5 of the scenario): 0.17..0.38.
MARGIN = 0.15


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("ev") / "interest"
    return builtin_scenario("interest", out, seed=0, n_takes=3, seconds=30.0)


@pytest.fixture(scope="module")
def report(capture):
    return evaluate_capture(capture, seed=0, n_seeds=3, settings=SETTINGS)


def test_report_has_every_figure_for_every_policy(report):
    assert report["rows"] == ["real", "value", "greedy", "random"]
    assert report["n_folds"] == 3 and report["has_answer"]
    for row in report["rows"]:
        assert set(report["figures"][row]) == set(FIGURES)
    always_real = {"transition_jump_deg", "transition_ratio", "transitions_per_min"}
    for row in report["rows"]:
        for name in FIGURES:
            s = report["figures"][row][name]
            if row == "real" and name in always_real:
                assert s["n"] == 0  # the real motion has no transitions
                continue
            assert s["n"] == 3, (row, name)  # one value per fold
            assert s["min"] <= s["mean"] <= s["max"] and s["std"] >= 0
    # the ceiling: the real motion is the realised answer
    assert report["figures"]["real"]["posture_share"]["mean"] > 0.95
    assert report["figures"]["real"]["nod_f1"]["mean"] > 0.9
    assert [f["test"] for f in report["folds"]] == [[t] for t in report["takes"]]


def test_value_beats_random_on_the_right_posture(report):
    v = report["figures"]["value"]["posture_share"]["mean"]
    r = report["figures"]["random"]["posture_share"]["mean"]
    assert v >= r + MARGIN, (v, r)
    # random sits near its own chance level
    assert abs(r - report["figures"]["random"]["posture_chance"]["mean"]) < 0.15


def test_write_report_json_and_html(report, tmp_path):
    out = tmp_path / "new" / "report"
    paths = write_report(report, out)
    data = json.loads(paths["json"].read_text(), parse_constant=lambda c: pytest.fail(c))
    assert data["figures"]["value"]["posture_share"]["mean"] == pytest.approx(
        report["figures"]["value"]["posture_share"]["mean"])
    assert data["versions"]["kinesics"] and data["settings"]["n_codes"] == 30
    page = paths["html"].read_text()
    imgs = page.split("data:image/png;base64,")[1:]
    assert len(imgs) >= 3  # timeline, MI, comparison
    for chunk in imgs:
        png = base64.b64decode(chunk.split("'")[0])
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000
    assert "posture_share" in page and "pitch" in page  # figures and the MI table
    assert not list(out.glob(".*.tmp"))  # atomic: no temporary files left
    text = format_table(report)
    assert text.splitlines()[0].split()[0] == "row" and "value" in text


def test_write_report_refuses_a_file_as_folder(report, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(KinesicsError):
        write_report(report, f)


def test_capture_without_answers_and_cli_json(capture, tmp_path, capsys):
    bare = tmp_path / "bare"
    bare.mkdir()
    for p in capture.iterdir():
        if p.suffix in (".bvh", ".wav"):
            shutil.copy(p, bare / p.name)
    rc = main(["evaluate", str(bare), "--out", str(tmp_path / "rep"), "--folds", "2",
               "--seeds", "1", "--policies", "value,random", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["has_answer"] is False and out["policies"] == ["value", "random"]
    assert out["figures"]["value"]["posture_share"]["mean"] is None  # no answer: no posture
    assert out["figures"]["value"]["mi_bits"]["n"] == 2
    assert out["figures"]["value"]["jerk_ratio"]["mean"] > 0
    assert (tmp_path / "rep" / "report.html").is_file()


def test_cli_errors(capture, tmp_path, capsys):
    assert main(["evaluate", str(capture), "--out", str(tmp_path / "r"), "--folds", "9"]) == 2
    assert "folds" in capsys.readouterr().err
    assert main(["evaluate", str(capture), "--out", str(tmp_path / "r"),
                 "--policies", "best"]) == 2
    assert "polic" in capsys.readouterr().err


def test_diagnosis_ceilings_and_cli(capture, tmp_path, capsys):
    rep = evaluate_capture(capture, seed=0, n_seeds=1, settings=SETTINGS,
                           policies=("value", "random"), diagnose=True)
    d = rep["diagnosis"]
    f = d["figures"]
    for name in ("feature_ceiling", "all_features_ceiling", "retention", "value_bacc",
                 "state_value_bacc", "state_argmax_bacc", "graph_reach_median_s",
                 "feature_lag_s", "nod_cue_excess_bits"):
        assert f[name]["n"] == 3, name
    for name in ("feature_ceiling", "all_features_ceiling", "state_argmax_bacc", "value_bacc"):
        assert 1 / 3 - 1e-9 <= f[name]["min"] <= f[name]["max"] <= 1.0, name
    assert 0.0 <= f["feature_lag_s"]["min"] <= f["feature_lag_s"]["max"] <= 1.0
    # retention is the value policy over the feature ceiling, fold by fold
    for fold in d["folds"]:
        g = fold["figures"]
        assert g["retention"] == pytest.approx(g["value_bacc"] / g["feature_ceiling"])
    assert f["value_bacc"]["mean"] == pytest.approx(rep["figures"]["value"]["posture_bacc"]
                                                    ["mean"])
    # synthetic styles: the current feature combination tells the posture well
    assert f["feature_ceiling"]["mean"] > 1 / 3 + 0.2
    rc = main(["evaluate", str(capture), "--out", str(tmp_path / "r"), "--folds", "2",
               "--seeds", "1", "--policies", "value", "--diagnose"])
    assert rc == 0
    assert "feature_ceiling" in capsys.readouterr().out
    assert "Ceilings per step" in (tmp_path / "r" / "report.html").read_text()


def test_bacc_map_and_lag_by_hand():
    """The balanced-accuracy map picks, per key, the state whose frames it covers the largest
    share of (not the majority), and lagged() delays inside each take."""
    import numpy as np

    from kinesics.evaluation.diagnose import bacc_map, lagged

    # key 0: 8 frames of state 0 and 2 of state 1 -- but state 1 has only 2 frames in all,
    # so key 0 covers all of state 1: balanced accuracy prefers 1 for key 0
    keys = np.array([0] * 10 + [1] * 30)
    states = np.array([0] * 8 + [1] * 2 + [0] * 30)
    np.testing.assert_array_equal(bacc_map(keys, states, 3), [1, 0, 0])
    x = np.arange(10)
    np.testing.assert_array_equal(lagged(x, 2, [4, 6]), [0, 0, 0, 1, 4, 4, 4, 5, 6, 7])
    np.testing.assert_array_equal(lagged(x, 0, [10]), x)
