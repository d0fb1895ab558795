"""`kinesics graph build | info | walk` through kinesics.cli.main."""

from __future__ import annotations

import json

import numpy as np

from kinesics.cli import main
from kinesics.graph import MotionGraph
from kinesics.motion.bvh import read_bvh, write_bvh


def _write_takes(takes, folder):
    paths = []
    for n, m in enumerate(takes):
        p = folder / f"take{n}.bvh"
        write_bvh(m, p)
        paths.append(str(p))
    return paths


def test_build_info_walk(takes, tmp_path, capsys):
    paths = _write_takes(takes, tmp_path)
    out = tmp_path / "g.kgraph"
    assert main(["graph", "build", *paths, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("frames", "nodes", "continuation_edges", "transition_edges", "share_kept",
                "seconds"):
        assert key in summary
    assert summary["frames"] == sum(m.n_frames for m in takes)
    g = MotionGraph.load(out)
    assert summary["nodes"] == g.n_nodes
    assert g.take_names == ("take0", "take1", "take2")

    assert main(["graph", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["nodes"] == g.n_nodes and info["transition_edges"] == summary["transition_edges"]
    assert main(["graph", "info", str(out)]) == 0
    assert "nodes:" in capsys.readouterr().out

    bvh = tmp_path / "walk.bvh"
    assert main(["graph", "walk", str(out), "--seconds", "10", "--seed", "3",
                 "--out", str(bvh)]) == 0
    m = read_bvh(bvh)
    assert m.n_frames == round(10 * g.fps)
    bvh2 = tmp_path / "walk2.bvh"
    assert main(["graph", "walk", str(out), "--seconds", "10", "--seed", "3",
                 "--out", str(bvh2)]) == 0
    np.testing.assert_allclose(read_bvh(bvh2).rotations, m.rotations)


def test_errors_are_one_line_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.kgraph"
    bad.write_bytes(b"not a graph at all")
    assert main(["graph", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("kinesics: error:") and "\n" not in err
    assert main(["graph", "walk", str(bad), "--seconds", "1", "--out",
                 str(tmp_path / "x.bvh")]) == 2
    assert not (tmp_path / "x.bvh").exists()
