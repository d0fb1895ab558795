"""What no input may do to the command line: every failure is exit status 2 with one line that
names the file (and line or field), no traceback, nothing written and no temporary file left,
in well under 5 s. Also: numeric options have ranges, outputs are committed together, SIGTERM
is handled like Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from kinesics.cli import main
from kinesics.graph import build_graph
from kinesics.motion.bvh import write_bvh
from tests.audio.signals import harmonic
from tests.graph.synthetic import sine_take

TINY = Path(__file__).parent / "motion" / "data" / "tiny.bvh"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A BVH take, a graph file and a speech WAV."""
    d = tmp_path_factory.mktemp("inputs")
    take = sine_take(20.0, seed=0)
    write_bvh(take, d / "take.bvh")
    build_graph([take, sine_take(20.0, seed=1)], names=["a", "b"]).save(d / "g.kgraph")
    sr = 16000
    x = np.concatenate([harmonic(180.0, 2.0, sr), np.zeros(sr // 2), harmonic(240.0, 1.5, sr)])
    sf.write(str(d / "voice.wav"), x, sr, subtype="PCM_16")
    return d


def fails_cleanly(argv: list[str], capsys, out_dir: Path, pattern: str) -> str:
    """Run ``kinesics argv``: exit 2, one stderr line matching ``pattern``, no traceback, no new
    file in ``out_dir``, fast."""
    before = sorted(os.listdir(out_dir))
    t0 = time.perf_counter()
    rc = main(argv)
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(
        ("read ", "sync: ", "capture: "))]  # progress lines are not errors
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    import re

    assert re.search(pattern, lines[0]), lines[0]
    assert sorted(os.listdir(out_dir)) == before, "an output or a temporary file was left"
    assert elapsed < 5.0
    return lines[0]


# ---------------------------------------------------------------------------- numeric ranges

RANGES = [
    (["bvh", "convert", "{bvh}", "--out", "{o}/x.bvh", "--fps", "0.001"], "--fps"),
    (["bvh", "convert", "{bvh}", "--out", "{o}/x.bvh", "--fps", "1e9"], "--fps"),
    (["bvh", "convert", "{bvh}", "--out", "{o}/x.bvh", "--fps", "nan"], "--fps"),
    (["bvh", "convert", "{bvh}", "--out", "{o}/x.bvh", "--precision", "40"], "--precision"),
    (["features", "{wav}", "--out", "{o}/f.csv", "--fps", "0.001"], "--fps"),
    (["features", "{wav}", "--out", "{o}/f.csv", "--fps", "1e9"], "--fps"),
    (["features", "{wav}", "--out", "{o}/f.csv", "--window", "0"], "--window"),
    (["features", "{wav}", "--out", "{o}/f.csv", "--pitch-floor", "1"], "--pitch-floor"),
    (["features", "{wav}", "--out", "{o}/f.csv", "--channel", "-1"], "--channel"),
    (["graph", "walk", "{graph}", "--seconds", "inf", "--out", "{o}/w.bvh"], "--seconds"),
    (["graph", "walk", "{graph}", "--seconds", "1e5", "--out", "{o}/w.bvh"], "--seconds"),
    (["graph", "walk", "{graph}", "--seconds", "0", "--out", "{o}/w.bvh"], "--seconds"),
    (["graph", "walk", "{graph}", "--seconds", "2", "--seed", "-1", "--out", "{o}/w.bvh"],
     "--seed"),
    (["graph", "build", "{bvh}", "--out", "{o}/g", "--blend-s", "0"], "--blend-s"),
    (["graph", "build", "{bvh}", "--out", "{o}/g", "--threshold-quantile", "2"],
     "--threshold-quantile"),
    (["countdown", "{wav}", "--out", "{o}/s.wav", "--settle-s", "-1"], "--settle-s"),
    (["sync", "{bvh}", "{wav}", "--out", "{o}/c", "--cue-threshold", "2"], "--cue-threshold"),
    (["sync", "{bvh}", "{wav}", "--out", "{o}/c", "--reaction-s", "inf"], "--reaction-s"),
    (["train", "{o}", "--out", "{o}/m.kin", "--seed", "-1"], "--seed"),
    (["train", "{o}", "--out", "{o}/m.kin", "--codes", "1"], "--codes"),
    (["train", "{o}", "--out", "{o}/m.kin", "--gamma", "1"], "--gamma"),
    (["quantize", "{o}", "--levels", "1"], "--levels"),
    (["quantize", "{o}", "--seed", "-1"], "--seed"),
    (["generate", "m.kin", "{wav}", "--out", "{o}/g.bvh", "--seed", "-1"], "--seed"),
    (["refine", "m.kin", "f.csv", "--out", "{o}/n.kin", "--undo-last", "-1"], "--undo-last"),
    (["evaluate", "{o}", "--out", "{o}/r", "--folds", "1"], "--folds"),
    (["demo", "--out", "{o}/d", "--seconds", "1e9"], "--seconds"),
]


@pytest.mark.parametrize(("argv", "option"), RANGES, ids=[" ".join(a[:2]) + " " + o
                                                           for a, o in RANGES])
def test_numbers_out_of_range_are_refused_before_any_work(argv, option, inputs, tmp_path,
                                                          capsys):
    subs = {"bvh": str(inputs / "take.bvh"), "wav": str(inputs / "voice.wav"),
            "graph": str(inputs / "g.kgraph"), "o": str(tmp_path)}
    argv = [a.format(**subs) for a in argv]
    line = fails_cleanly(argv, capsys, tmp_path, f"argument {option}: expected")
    assert "got" in line


def test_every_range_is_in_the_help(capsys):
    with pytest.raises(SystemExit):
        from kinesics.cli import build_parser

        build_parser().parse_args(["graph", "walk", "--help"])
    text = capsys.readouterr().out
    assert "above 0 and at most 86400" in " ".join(text.split())


def _choices(parser) -> dict:
    import argparse

    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_a_named_command_builds_its_own_module_and_parses_as_the_full_parser():
    """``COMMANDS`` names the module that adds each command (a command line builds only that
    module's parsers): every command is there, with the module that really adds it, and the
    one-module parser gives the same arguments as the full one."""
    from kinesics.cli import COMMANDS, build_parser

    full = _choices(build_parser())
    assert set(COMMANDS) == set(full)
    for command in COMMANDS:
        alone = _choices(build_parser(command))
        assert command in alone
        assert all(COMMANDS[c] == COMMANDS[command] for c in alone)
    argv = ["generate", "m.kin", "s.wav", "--out", "o.bvh", "--seed", "3"]
    assert vars(build_parser("generate").parse_args(argv)) == \
        vars(build_parser().parse_args(argv))


# ---------------------------------------------------------------------------- output paths


def _writers(inputs, model, feedback) -> dict[str, list[str]]:
    return {
        "bvh convert": ["bvh", "convert", str(inputs / "take.bvh"), "--out"],
        "graph build": ["graph", "build", str(inputs / "take.bvh"), "--out"],
        "graph walk": ["graph", "walk", str(inputs / "g.kgraph"), "--seconds", "2", "--out"],
        "features": ["features", str(inputs / "voice.wav"), "--out"],
        "countdown": ["countdown", str(inputs / "voice.wav"), "--out"],
        "train": ["train", str(inputs), "--out"],
        "generate": ["generate", str(model), str(inputs / "voice.wav"), "--out"],
        "refine": ["refine", str(model), str(feedback), "--out"],
    }


BAD_OUTPUTS = {
    "a folder": ("{o}/dir", r"cannot write .*dir: is a folder"),
    "an empty name": ("", r"cannot write '': expected a file name"),
    "a 300-character name": ("{o}/" + "n" * 300, r"300 bytes long, more than the 255"),
    "a missing folder": ("{o}/nowhere/x", r"the folder .*nowhere does not exist"),
    "a device": ("/dev/full", r"cannot write /dev/full: is a character device, not a regular"),
}


@pytest.mark.parametrize("bad", list(BAD_OUTPUTS))
@pytest.mark.parametrize("writer", ["bvh convert", "graph build", "graph walk", "features",
                                    "countdown", "train", "generate", "refine"])
def test_bad_outputs_are_refused_by_every_writer(writer, bad, inputs, interest_model, tmp_path,
                                                 capsys):
    feedback = tmp_path / "fb.csv"
    feedback.write_text("edge,combination,label\n0,0,good\n")
    (tmp_path / "dir").mkdir()
    argv = _writers(inputs, interest_model[1], feedback)[writer]
    out, pattern = BAD_OUTPUTS[bad]
    fails_cleanly(argv + [out.format(o=tmp_path)], capsys, tmp_path, pattern)
    assert Path("/dev/full").is_char_device()


@pytest.mark.parametrize("bad", ["a file", "a missing parent"])
def test_bad_output_folders_are_refused(bad, inputs, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = str(tmp_path / ("file" if bad == "a file" else "no/such/dir"))
    fails_cleanly(["sync", str(inputs / "take.bvh"), str(inputs / "voice.wav"), "--out", out],
                  capsys, tmp_path, r"cannot (write into|create the folder)")


def test_two_outputs_on_one_file_are_refused(inputs, tmp_path, capsys):
    fails_cleanly(["features", str(inputs / "voice.wav"), "--out", str(tmp_path / "a.csv"),
                   "--plot", str(tmp_path / "a.csv")], capsys, tmp_path,
                  r"--plot .*expected a file name ending in|two outputs name the same file")


# ---------------------------------------------------------------------------- partial output


def test_features_with_a_bad_plot_writes_no_csv(inputs, tmp_path, capsys):
    fails_cleanly(["features", str(inputs / "voice.wav"), "--out", str(tmp_path / "c.csv"),
                   "--plot", str(tmp_path / "p.xyz")], capsys, tmp_path,
                  r"--plot .*p\.xyz: expected a file name ending in \.png, \.pdf, \.svg")


def test_a_failing_second_output_takes_the_first_back(inputs, tmp_path, capsys, monkeypatch):
    import kinesics.cli.audio as cli_audio
    from kinesics.errors import KinesicsError

    (tmp_path / "c.csv").write_text("previous")

    def broken(path, *a, **k):
        raise KinesicsError(f"cannot write plot {path}: renderer failed")

    monkeypatch.setattr(cli_audio, "plot_features", broken)
    fails_cleanly(["features", str(inputs / "voice.wav"), "--out", str(tmp_path / "c.csv"),
                   "--plot", str(tmp_path / "p.png")], capsys, tmp_path, r"renderer failed")
    assert (tmp_path / "c.csv").read_text() == "previous"


def _run_and_terminate(argv: list[str], folder: Path, sig: int) -> tuple[int, list[str]]:
    """Start ``kinesics argv`` in a subprocess, wait for its temporary output, send ``sig``."""
    # a shell's background job starts with SIGINT ignored, and Python keeps it so: give the
    # child the default disposition, as a terminal would
    proc = subprocess.Popen([sys.executable, "-m", "kinesics", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=folder,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any(n.endswith(".tmp") for n in os.listdir(folder)):
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    time.sleep(0.3)  # let it write for a moment
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    return proc.returncode, [err.decode()] + sorted(os.listdir(folder))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_long_write_leaves_nothing(sig, inputs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    rc, (err, *left) = _run_and_terminate(
        ["graph", "walk", str(inputs / "g.kgraph"), "--seconds", "86400", "--out",
         str(out / "walk.bvh")], out, sig)
    assert rc == 128 + sig if sig == signal.SIGTERM else rc == 130, err
    assert left == [], left
    assert "no output was written" in err and "Traceback" not in err


def test_sigterm_during_generate_leaves_no_temporary_file(interest_model, tmp_path):
    sr = 16000
    long = tmp_path / "long.wav"
    x = np.tile(harmonic(190.0, 2.0, sr), 150)  # 5 minutes
    sf.write(str(long), x, sr, subtype="PCM_16")
    out = tmp_path / "out"
    out.mkdir()
    rc, (err, *left) = _run_and_terminate(
        ["generate", str(interest_model[1]), str(long), "--out", str(out / "r.bvh"),
         "--features-out", str(out / "r.csv")], out, signal.SIGTERM)
    assert rc == 128 + signal.SIGTERM and left == [], (err, left)


# ---------------------------------------------------------------------------- refine CSV


CSV_CASES = {
    "short row": (b"edge,combination,label\n0,0\n", r"fb\.csv:2: expected 3 fields"),
    "huge field": (b"edge,combination,label\n0,0,\"" + b"x" * 200_000 + b"\"\n",
                   r"fb\.csv:2: not a valid CSV row \(field larger than field limit"),
    "not UTF-8": (b"edge,combination,label\n0,0,g\xffood\n",
                  r"fb\.csv:2: expected UTF-8 text, found the byte 0xff at column 6"),
    "unknown label": (b"edge,combination,label\n0,0,good\n1,0,great\n",
                      r"fb\.csv:3: label must be one of good, bad, very_bad, found 'great'"),
    "edge not a number": (b"edge,combination,label\nx,0,good\n",
                          r"fb\.csv:2: edge must be a whole number, found 'x'"),
    "edge not in the model": (b"edge,combination,label\n999999,0,good\n",
                              r"fb\.csv:2: edge 999999 does not exist: the model has edges 0 "
                              r"to \d+"),
    "combination not in the model": (b"edge,combination,label\n0,77,bad\n",
                                     r"fb\.csv:2: combination 77 does not exist"),
    "no header": (b"0,0,good\n", r"fb\.csv:1: expected a header with the columns edge"),
    "empty": (b"", r"fb\.csv:1: expected a header .* the file is empty"),
    "NUL byte": (b"edge,combination,label\n0,0,go\x00od\n", r"fb\.csv:2: "),
}


@pytest.mark.parametrize("name", list(CSV_CASES))
def test_refine_csv_errors_name_file_and_line(name, interest_model, tmp_path, capsys):
    data, pattern = CSV_CASES[name]
    fb = tmp_path / "fb.csv"
    fb.write_bytes(data)
    out = tmp_path / "out"
    out.mkdir()
    fails_cleanly(["refine", str(interest_model[1]), str(fb), "--out", str(out / "n.kin")],
                  capsys, out, pattern)


# ---------------------------------------------------------------------------- inputs named


def test_inputs_that_are_not_files_are_named(inputs, interest_model, tmp_path, capsys):
    os.symlink(tmp_path / "gone.wav", tmp_path / "broken.wav")
    (tmp_path / "d").mkdir()
    out = tmp_path / "out"
    out.mkdir()
    model = str(interest_model[1])
    for argv, pattern in [
        (["info", str(tmp_path / "d")], r"d: is a folder, not a file; expected a kinesics model"),
        (["info", "/dev/null"], r"/dev/null: is a character device, not a file"),
        (["generate", model, str(tmp_path / "broken.wav"), "--out", str(out / "x.bvh")],
         r"broken\.wav: broken symbolic link: it points to"),
        (["features", "/dev/null", "--out", str(out / "f.csv")], r"/dev/null: is a character"),
        (["bvh", "info", str(tmp_path / "d")], r"d: is a folder, not a file; expected a BVH"),
        (["graph", "info", str(tmp_path / "broken.wav")], r"broken symbolic link"),
    ]:
        fails_cleanly(argv, capsys, out, pattern)


BVH_CASES = {
    "Frame Time 1e-320": (lambda t: t.replace("Frame Time: 0.5", "Frame Time: 1e-320"),
                          r"tiny\.bvh:32: Frame Time: expected seconds per frame from"),
    "7 channels": (lambda t: t.replace("CHANNELS 1 Xrotation", "CHANNELS 7 Xrotation"),
                   r"tiny\.bvh:23: CHANNELS: a joint has 0 to 6 channels, found a count of 7"),
    "OFFSET 1e308": (lambda t: t.replace("OFFSET 1.0 0.0 0.0", "OFFSET 1e308 0.0 0.0"),
                     r"tiny\.bvh:12: OFFSET: expected a number of magnitude at most 1e\+09"),
}


@pytest.mark.parametrize("name", list(BVH_CASES))
def test_odd_bvh_messages_name_file_and_line(name, tmp_path, capsys):
    bad = tmp_path / "in" / "tiny.bvh"
    bad.parent.mkdir()
    bad.write_text(BVH_CASES[name][0](TINY.read_text()))
    out = tmp_path / "out"
    out.mkdir()
    for argv in (["bvh", "convert", str(bad), "--out", str(out / "x.bvh")],
                 ["graph", "build", str(bad), "--out", str(out / "g")]):
        fails_cleanly(argv, capsys, out, BVH_CASES[name][1])


def test_degenerate_motion_is_refused_before_any_cost(tmp_path, capsys):
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    J = 3000
    for j in range(1, J):
        lines += [f"JOINT j{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * J
    head = "\n".join(lines)
    rng = np.random.default_rng(0)
    rows = "\n".join(" ".join(f"{v:.2f}" for v in r) for r in rng.uniform(-5, 5, (5, 3 * J + 3)))
    (tmp_path / "deep.bvh").write_text(f"{head}\nMOTION\nFrames: 5\nFrame Time: 0.04\n{rows}\n")
    (tmp_path / "zero.bvh").write_text(f"{head}\nMOTION\nFrames: 0\nFrame Time: 0.04\n")
    out = tmp_path / "out"
    out.mkdir()
    fails_cleanly(["graph", "build", str(tmp_path / "deep.bvh"), "--out", str(out / "g")],
                  capsys, out, r"take 'deep' has 5 frame\(s\), fewer than the \d+ a transition")
    fails_cleanly(["graph", "build", str(tmp_path / "zero.bvh"), "--out", str(out / "g")],
                  capsys, out, r"take 'zero' has no frames")
