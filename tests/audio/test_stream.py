"""StreamingExtractor gives exactly the batch values, for any way the audio is cut into blocks."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.audio import (
    Audio,
    FeatureTrack,
    ProsodyConfig,
    StreamingExtractor,
    extract_features,
)
from kinesics.audio.prosody import _plan_for
from kinesics.errors import AudioError
from tests.audio.signals import harmonic


def _speechlike(seconds, sr, rng):
    """Gliding-pitch bursts with pauses and noise: exercises voicing and the path finder."""
    n = int(seconds * sr)
    t = np.arange(n) / sr
    f0 = 140 + 60 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    x = sum(np.sin(h * phase) / h for h in range(1, 8))
    gate = (np.sin(2 * np.pi * 1.3 * t) > -0.3).astype(float)
    return 0.3 * x * gate + 0.01 * rng.standard_normal(n)


def _stream(x, sr, fps, sizes, config=None, channel=None):
    ex = StreamingExtractor(sr, fps, config, channel=channel)
    out, i, j = [], 0, 0
    while i < len(x):
        n = sizes[j % len(sizes)]
        out.append(ex.push(x[i:i + n]))
        i += n
        j += 1
    out.append(ex.flush())
    return FeatureTrack.concatenate(out), out, ex


@pytest.mark.parametrize("sizes", [[1], [2], [7], [13], [97], [160], [1601], [4410], [10**7],
                                   [1, 5000, 3, 17, 1, 1, 2999], [0, 400, 0, 0, 1, 33]])
def test_stream_equals_batch_for_any_block_size(rng, sizes):
    sr = 8000.0
    x = _speechlike(2.4, sr, rng)
    batch = extract_features(Audio(x, sr), 30.0)
    got, parts, ex = _stream(x, sr, 30.0, sizes)
    assert got.n_frames == batch.n_frames
    np.testing.assert_array_equal(got.values, batch.values)  # bit-identical
    np.testing.assert_allclose(got.times_s(), batch.times_s())
    # each part starts where the previous one ended, and flush adds nothing new
    assert parts[-1].n_frames == 0
    starts = np.cumsum([0] + [p.n_frames for p in parts[:-1]])
    for p, s in zip(parts, starts, strict=True):
        assert p.start_s == pytest.approx(s / 30.0)
    assert ex.n_frames == batch.n_frames and ex.n_samples == len(x)


@pytest.mark.parametrize("sr,fps", [(16000.0, 1 / 0.041667), (48000.0, 30.0), (44100.0, 29.97),
                                    (22050.0, 60.0)])
def test_stream_equals_batch_at_other_rates(rng, sr, fps):
    x = _speechlike(3.1, sr, rng)
    batch = extract_features(Audio(x, sr), fps)
    for sizes in ([509], [int(sr // 10)], [3, 20011, 1]):
        got, _, _ = _stream(x, sr, fps, sizes)
        np.testing.assert_array_equal(got.values, batch.values)


@pytest.mark.parametrize("cfg", [ProsodyConfig(semitones=True),
                                 ProsodyConfig(semitones=True, pitch_reference_hz=150.0),
                                 ProsodyConfig(window_s=0.37, hop_s=0.2, time_step_s=0.015),
                                 ProsodyConfig(analysis_rate_hz=None, hop_s=0.25)])
def test_stream_equals_batch_with_other_configs(rng, cfg):
    sr = 16000.0
    x = _speechlike(3.3, sr, rng)
    batch = extract_features(Audio(x, sr), 25.0, cfg)
    got, _, _ = _stream(x, sr, 25.0, [777, 1, 3203], cfg)
    np.testing.assert_array_equal(got.values, batch.values)


def test_stream_stereo_blocks_match_batch_mixdown(rng):
    sr = 16000.0
    st = np.stack([_speechlike(2.2, sr, rng), harmonic(300.0, 2.2, sr)], axis=1)
    for channel in (None, 1):
        batch = extract_features(Audio.from_array(st, sr, channel=channel), 30.0)
        got, _, _ = _stream(st, sr, 30.0, [1234, 55], channel=channel)
        np.testing.assert_array_equal(got.values, batch.values)


def test_frames_are_emitted_as_soon_as_their_time_is_reached(rng):
    sr, fps = 16000.0, 30.0
    x = _speechlike(3.0, sr, rng)
    ex = StreamingExtractor(sr, fps)
    total = 0
    for i in range(0, len(x), 1000):
        total += ex.push(x[i:i + 1000]).n_frames
        # every frame whose time i/fps has been reached is out, none later
        assert total == int(np.floor(min(i + 1000, len(x)) * fps / sr + 1e-9))
    lo, hi = ex.latency_s
    assert 0.04 < lo < hi <= lo + ProsodyConfig().hop_s + 1e-9


def test_long_stream_memory_stays_bounded(rng):
    sr = 8000.0
    ex = StreamingExtractor(sr, 30.0, ProsodyConfig(semitones=True, bank="paper"))
    block = _speechlike(1.0, sr, rng)
    sizes = []
    for _ in range(120):  # 2 minutes: 12000 analysis frames, 240 segments
        ex.push(block)
        sizes.append((len(ex._buf), ex._seg.sums.shape[1], len(ex._seg.medians)))
    assert max(s[0] for s in sizes) < 4 * sr  # samples kept
    assert max(s[1] for s in sizes) < 1000  # cumulative-sum columns kept
    assert max(s[2] for s in sizes) < 100  # running medians kept


def test_stream_rejects_bad_blocks():
    ex = StreamingExtractor(16000.0, 30.0)
    with pytest.raises(AudioError, match="non-finite"):
        ex.push(np.array([0.0, np.nan]))
    with pytest.raises(AudioError, match="channel 3 does not exist"):
        StreamingExtractor(16000.0, 30.0, channel=3).push(np.zeros((10, 2)))
    with pytest.raises(AudioError, match="fps"):
        StreamingExtractor(16000.0, -1.0)
    with pytest.raises(AudioError, match="sample rate"):
        StreamingExtractor("fast", 30.0)


def test_long_window_columns_equal_a_long_main_window_and_stream_equally():
    """``long_window_s`` adds the five statistics over the longer window: the same values as a
    config whose main window is that long, and the stream still equals the batch."""
    from kinesics.audio import Audio, ProsodyConfig, StreamingExtractor, extract_features

    rng = np.random.default_rng(7)
    sr = 16000
    t = np.arange(int(6.3 * sr)) / sr
    f0 = 140 + 40 * np.sin(2 * np.pi * 0.3 * t)
    x = 0.3 * np.sin(2 * np.pi * np.cumsum(f0) / sr) * (np.sin(2 * np.pi * 0.5 * t) > -0.3)
    x = x + 0.001 * rng.normal(size=len(t))
    audio = Audio.from_array(x, sr)
    both = extract_features(audio, 30.0, ProsodyConfig(long_window_s=3.0, bank="paper"))
    assert both.names[5:] == tuple(n + "_long" for n in both.names[:5])
    short = extract_features(audio, 30.0, ProsodyConfig(bank="paper"))
    long = extract_features(audio, 30.0, ProsodyConfig(window_s=3.0, bank="paper"))
    np.testing.assert_array_equal(both.values[:, :5], short.values)
    np.testing.assert_allclose(both.values[:, 5:], long.values, rtol=1e-12, atol=1e-9)
    assert not np.allclose(both.values[:, 1], both.values[:, 6])
    ex = StreamingExtractor(sr, 30.0, ProsodyConfig(long_window_s=3.0, bank="paper"))
    parts = [ex.push(x[a:a + 1601]) for a in range(0, len(x), 1601)]
    streamed = np.concatenate([p.values for p in parts])
    np.testing.assert_array_equal(streamed, both.values)


def _random_sizes(rng, n=400):
    """Block sizes with many 0- and 1-sample blocks among short and long ones."""
    kinds = rng.integers(0, 5, size=n)
    return [int(s) for s in np.select([kinds == 0, kinds == 1, kinds == 2, kinds == 3],
                                      [0, 1, rng.integers(2, 50, size=n),
                                       rng.integers(50, 3000, size=n)],
                                      rng.integers(3000, 20000, size=n))]


RICH_CONFIGS = [
    ProsodyConfig(bank="rich"),
    ProsodyConfig(bank="rich", semitones=True),
    ProsodyConfig(bank="rich", semitones=True, pitch_reference_hz=150.0, long_window_s=3.0),
    # a short look-back and small windows: the stream trims while the signal runs
    ProsodyConfig(bank="rich", lookback_s=1.5, windows_s=(1.3,), speech_windows_s=(0.4, 1.5),
                  slope_windows_s=(0.2, 0.7), final_slope_s=0.15, run_gap_s=0.05),
    ProsodyConfig(bank="rich", window_s=0.37, hop_s=0.2, time_step_s=0.015,
                  slope_windows_s=(0.3, 2.0)),
]


@pytest.mark.parametrize("cfg", RICH_CONFIGS)
@pytest.mark.parametrize("seed", [0, 1])
def test_rich_stream_equals_batch_for_random_block_sizes(cfg, seed):
    rng = np.random.default_rng(seed)
    sr = 8000.0 if seed == 0 else 16000.0
    x = _speechlike(7.3, sr, rng)
    batch = extract_features(Audio(x, sr), 30.0, cfg)
    assert batch.n_features == len(batch.names) > 5
    one_by_one = seed == 0 and cfg is RICH_CONFIGS[3]  # slow (58k pushes): once is enough
    for sizes in (_random_sizes(rng), [0, 1, 0, 0, 2, 1601]) + (([1],) if one_by_one else ()):
        got, parts, _ = _stream(x, sr, 30.0, sizes, cfg)
        np.testing.assert_array_equal(got.values, batch.values)  # bit-identical
        assert got.names == batch.names and parts[-1].n_frames == 0


def test_rich_stream_equals_batch_at_48khz(rng):
    sr = 48000.0
    x = _speechlike(4.2, sr, rng)
    cfg = ProsodyConfig(bank="rich")
    batch = extract_features(Audio(x, sr), 1 / 0.041667, cfg)
    got, _, _ = _stream(x, sr, 1 / 0.041667, _random_sizes(rng), cfg)
    np.testing.assert_array_equal(got.values, batch.values)


def test_rich_long_stream_memory_stays_bounded_and_values_equal_batch(rng):
    """Four minutes through a rich extractor with a 10 s look-back: what it keeps stops
    growing once the look-back is full, and every frame still equals the batch one."""
    sr = 8000.0
    cfg = ProsodyConfig(bank="rich", lookback_s=10.0)
    ex = StreamingExtractor(sr, 30.0, cfg)
    block = _speechlike(1.0, sr, rng)
    sizes, parts = [], []
    for i in range(240):
        parts.append(ex.push(block[:(i * 37) % 8000]))  # blocks of varying length
        parts.append(ex.push(block[(i * 37) % 8000:]))
        sizes.append((len(ex._buf), ex._seg.sums.shape[1], ex._seg._buf.shape[1],
                      len(ex._seg.medians)))
    reach = _plan_for(sr, cfg).max_window_frames  # frames the statistics reach back to
    assert reach == 1000  # the 10 s look-back
    assert max(s[0] for s in sizes) < 4 * sr  # samples kept
    assert max(s[1] for s in sizes) < 2 * reach + 300  # cumulative-sum columns kept
    assert max(s[2] for s in sizes[120:]) == max(s[2] for s in sizes[:120])  # buffer capacity
    assert max(s[3] for s in sizes) < 100
    streamed = FeatureTrack.concatenate(parts)
    batch = extract_features(Audio(np.tile(block, 240), sr), 30.0, cfg)
    np.testing.assert_array_equal(streamed.values, batch.values)


@pytest.mark.parametrize(("fps", "cfg"), [(30.0, ProsodyConfig()),
                                          (7.0, ProsodyConfig(bank="paper", semitones=True)),
                                          (120.0, ProsodyConfig(long_window_s=3.0))])
def test_a_file_streamed_in_blocks_gives_the_batch_values(tmp_path, fps, cfg):
    """What `kinesics features` writes (memory flat in the file's length) equals the batch
    extractor bit for bit, raw pitch and intensity included."""
    import soundfile as sf

    from kinesics.audio import features_and_frames, read_audio
    from kinesics.audio.stream import stream_file_features

    sr = 16000
    t = np.arange(int(7.3 * sr)) / sr
    noise = 0.01 * np.random.default_rng(1).standard_normal(t.size)
    x = 0.3 * np.sin(2 * np.pi * (150 + 30 * np.sin(2 * np.pi * 0.5 * t)) * t) \
        * (np.sin(2 * np.pi * 0.7 * t) > 0) + noise
    path = tmp_path / "a.wav"
    sf.write(str(path), x, sr, subtype="FLOAT")
    track, pitch, inten = features_and_frames(read_audio(path), fps, cfg)
    parts = list(stream_file_features(path, fps, cfg, block_s=0.37, keep_raw=True))
    assert len(parts) > 10
    np.testing.assert_array_equal(np.concatenate([p[0].values for p in parts]), track.values)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), pitch)
    np.testing.assert_array_equal(np.concatenate([p[2] for p in parts]), inten)
    starts = [p[0].start_s for p in parts]
    assert np.all(np.diff(starts) > 0)


def test_streamed_file_errors_name_the_file(tmp_path):
    import soundfile as sf

    from kinesics.audio.stream import stream_file_features
    from kinesics.errors import AudioError

    path = tmp_path / "nan.wav"
    x = np.zeros(16000 * 8)
    x[16000 * 6 + 5] = np.nan
    sf.write(str(path), x, 16000, subtype="FLOAT")
    with pytest.raises(AudioError, match=r"nan\.wav: a non-finite sample \(NaN or infinity\) at "
                                         r"6\.000 s \(sample 96005\)"):
        list(stream_file_features(path, 30.0, block_s=1.0))
    sf.write(str(tmp_path / "short.wav"), np.zeros(800), 16000)
    with pytest.raises(AudioError, match=r"short\.wav: the audio lasts 0\.050 s, shorter than "
                                         r"the 1 s feature window"):
        list(stream_file_features(tmp_path / "short.wav", 30.0))


@pytest.mark.parametrize("cfg", [ProsodyConfig(bank="rich"),
                                 # a short look-back: the stream trims while rises are counted
                                 ProsodyConfig(bank="rich", lookback_s=1.5, windows_s=(1.3,),
                                               speech_windows_s=(0.4, 1.5), rise_z=(0.0, 2.0),
                                               rise_hold_s=0.1)])
def test_loud_rises_stream_equals_batch(cfg):
    """The loud_rise_* columns count rises frame by frame against a running level: any
    grouping of the audio into blocks gives the same values, bit for bit."""
    rng = np.random.default_rng(5)
    sr = 8000.0
    x = _speechlike(9.0, sr, rng)
    # loud bursts of 0.2-0.8 s at random times (+6 to +14 dB)
    env = np.ones(len(x))
    for start in np.sort(rng.uniform(0.5, 8.5, 8)):
        a = int(start * sr)
        env[a:a + int(rng.uniform(0.2, 0.8) * sr)] = 10 ** (rng.uniform(6, 14) / 20)
    x = 0.2 * x * env
    batch = extract_features(Audio(x, sr), 30.0, cfg)
    names = [n for n in batch.names if n.startswith("loud_rise_")]
    assert len(names) == 2
    for n in names:  # the signal rises more than once: the columns are exercised
        col = batch.column(n)
        assert np.sum(np.diff(col) < 0) >= 3
    for sizes in (_random_sizes(rng), [0, 1, 0, 0, 2, 1601], [8000]):
        got, _, _ = _stream(x, sr, 30.0, sizes, cfg)
        np.testing.assert_array_equal(got.values, batch.values)


@pytest.mark.parametrize("cfg", [ProsodyConfig(bank="rich"), RICH_CONFIGS[3],
                                 ProsodyConfig(bank="paper", long_window_s=3.0)])
def test_a_stream_of_some_columns_gives_those_columns_bit_for_bit(cfg, rng):
    """``columns``: the columns asked for hold exactly the values of a stream of every column
    (whatever group they are in: a window's statistics, the rises, the events, the integrated
    averages); the groups not asked for are NaN, and nothing else is."""
    from kinesics.audio import feature_names

    sr = 16000.0
    x = _speechlike(6.3, sr, rng)
    env = np.ones(len(x))  # loud bursts: the rises' columns change too
    for start in (0.8, 2.1, 3.9, 5.2):
        env[int(start * sr):int((start + 0.5) * sr)] = 4.0
    x = 0.2 * x * env
    full, _, _ = _stream(x, sr, 30.0, [1600], cfg)
    names = feature_names(cfg)
    D = len(names)
    if cfg.bank == "rich":
        assert np.sum(np.diff(full.column("loud_rise_z050")) < 0) >= 2
    picks = [[0], [D - 1], sorted(rng.choice(D, size=3, replace=False).tolist())]
    if cfg.bank == "rich":
        picks += [[names.index("pause_now_s")], [names.index("loud_rise_z050")],
                  [names.index("since_pause_s"), names.index("loudness_500ms")]]
    for cols in picks:
        ex = StreamingExtractor(sr, 30.0, cfg, columns=cols)
        got = np.concatenate([ex.push(x[a:a + 1600]).values for a in range(0, len(x), 1600)])
        np.testing.assert_array_equal(got[:, cols], full.values[:, cols])
        nan = np.isnan(got)
        assert not nan[:, cols].any()
        # a column is either computed (equal to the full stream's) or NaN throughout
        assert np.all(nan.all(axis=0) | ~nan.any(axis=0))
        np.testing.assert_array_equal(got[:, ~nan[0]], full.values[:, ~nan[0]])
        if cfg.bank == "rich":
            assert nan[0].sum() > D // 3  # most of the bank is skipped
    with pytest.raises(AudioError, match="feature columns must lie in"):
        StreamingExtractor(sr, 30.0, cfg, columns=[D])
