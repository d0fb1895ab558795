"""``kinesics demo`` with tiny settings: every file it promises, and the table."""

from __future__ import annotations

import json

from kinesics.audio import n_frames_for, read_audio
from kinesics.cli import main
from kinesics.motion.bvh import read_bvh


def test_demo_writes_models_responses_reports_and_table(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--seconds", "15", "--scenarios", "interest,anger",
               "--train-takes", "2", "--test-takes", "1", "--seeds", "1"])
    assert rc == 0
    table = capsys.readouterr().out
    rows = [line for line in table.splitlines() if line.startswith(("interest", "anger"))]
    assert len(rows) == 2
    for name in ("interest", "anger"):
        d = out / name
        assert (d / "model.kin").is_file()
        assert (d / "report" / "report.html").is_file()
        wav = d / "test" / f"{name}_new_00.wav"
        a = read_audio(wav)
        for pol in ("value", "greedy", "random"):
            m = read_bvh(d / "responses" / f"{name}_new_00.{pol}.bvh")
            assert m.n_frames == n_frames_for(len(a.samples), a.sample_rate, 30.0)
    summary = json.loads((out / "summary.json").read_text())
    assert [r["scenario"] for r in summary["rows"]] == ["interest", "anger"]
    for r in summary["rows"]:
        # the real motion is the answer realised: its posture and nods are found again
        assert r["posture_bacc"]["real"] > 0.95 and r["nod_f1"]["real"] > 0.9
        # numbers in the table are the summary's, in its order
        row = next(x for x in rows if x.startswith(r["scenario"]))
        cells = row.replace("|", " ").split()[1:]
        expect = [r["posture_bacc"][p] for p in ("value", "greedy", "random", "real")] + \
            [r["nod_f1"][p] for p in ("value", "greedy", "random")] + [r["nod_f1_chance"],
                                                                       r["nod_f1"]["real"]]
        assert cells == [f"{x:.2f}" for x in expect]


def test_demo_refuses_bad_settings(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--scenarios", "boredom"]) == 2
    assert "scenario" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "d"), "--seconds", "2"]) == 2
