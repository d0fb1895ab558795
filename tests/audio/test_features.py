"""FeatureTrack and the frame-count rule."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.audio import FeatureTrack, n_frames_for
from kinesics.errors import KinesicsError


def test_n_frames_for():
    assert n_frames_for(16000, 16000, 30) == 30
    assert n_frames_for(15999, 16000, 30) == 29
    assert n_frames_for(0, 16000, 30) == 0
    # 1 / 0.041667 fps over 10 s: frame i exists while i / fps <= 10 s
    fps = 1 / 0.041667
    assert n_frames_for(160000, 16000, fps) == int(np.floor(10 * fps + 1e-9))
    # float rounding must not lose the frame that lands exactly on the end
    assert n_frames_for(44100 * 3, 44100, 29.97) == int(3 * 29.97 + 1e-9)


def test_track_basics():
    v = np.arange(12, dtype=float).reshape(4, 3)
    t = FeatureTrack(v, ("pitch_a", "intensity_b", "c"), 25.0, start_s=2.0)
    assert t.n_frames == 4 and len(t) == 4 and t.n_features == 3
    np.testing.assert_allclose(t.times_s(), [2.0, 2.04, 2.08, 2.12])
    np.testing.assert_array_equal(t.column("intensity_b"), [1, 4, 7, 10])
    s = t[1:3]
    assert s.n_frames == 2 and s.start_s == pytest.approx(2.04)
    np.testing.assert_array_equal(s.values, v[1:3])
    assert t[-1].start_s == pytest.approx(2.12)
    assert t.select(["c", "pitch_a"]).names == ("c", "pitch_a")
    v[0, 0] = 99  # the track holds its own copy
    assert t.values[0, 0] == 0
    with pytest.raises(ValueError, match="read-only"):
        t.values[0, 0] = 1
    j = FeatureTrack.concatenate([t[:2], t[2:]])
    np.testing.assert_array_equal(j.values, t.values)
    assert j.start_s == 2.0


def test_track_errors():
    with pytest.raises(KinesicsError, match=r"shape \(T, 2\)"):
        FeatureTrack(np.zeros((3, 3)), ("a", "b"), 30.0)
    with pytest.raises(KinesicsError, match="fps"):
        FeatureTrack(np.zeros((3, 1)), ("a",), 0.0)
    with pytest.raises(KinesicsError, match="NaN"):
        FeatureTrack(np.full((3, 1), np.nan), ("a",), 30.0)
    with pytest.raises(KinesicsError, match="no feature named 'x'"):
        FeatureTrack(np.zeros((3, 1)), ("a",), 30.0).column("x")
    with pytest.raises(KinesicsError, match="step 1"):
        FeatureTrack(np.zeros((3, 1)), ("a",), 30.0)[::2]
    empty = FeatureTrack(np.zeros((0, 2)), ("a", "b"), 30.0)
    assert empty.n_frames == 0 and empty.times_s().shape == (0,)
