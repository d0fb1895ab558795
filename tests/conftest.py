"""Shared fixtures: a seeded rng, the shared real data (skipped with a reason when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("KINESICS_SHARED_DATA", ROOT.parent / "shared" / "data"))
REACTIDLE = SHARED_DATA / "motion" / "reactidle"
SPEECH = SHARED_DATA / "speech"
DATA_SKIP = (f"shared real data not found at {SHARED_DATA} (set KINESICS_SHARED_DATA or put "
             "the project's shared/data folder beside the repository)")


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator: tests are deterministic."""
    return np.random.default_rng(12345)


def reactidle_files() -> list[Path]:
    """All shared ReActIdle BVH files (empty when the data is absent)."""
    return sorted(REACTIDLE.glob("*/*.bvh")) if REACTIDLE.is_dir() else []


def speech_files(folder: str) -> list[Path]:
    """Shared speech WAV files of one corpus folder (empty when absent)."""
    d = SPEECH / folder
    return sorted(d.glob("*.wav")) if d.is_dir() else []


@pytest.fixture
def reactidle() -> list[Path]:
    """The shared ReActIdle BVH files; skips the test when they are absent."""
    files = reactidle_files()
    if not files:
        pytest.skip(DATA_SKIP)
    return files


@pytest.fixture
def speech_dir() -> Path:
    """The shared speech folder; skips the test when it is absent."""
    if not SPEECH.is_dir():
        pytest.skip(DATA_SKIP)
    return SPEECH


@pytest.fixture(scope="session")
def interest_capture(tmp_path_factory) -> Path:
    """A small built-in 'interest' scenario capture (procedural motion, synthetic speech) with a
    known answer: 3 takes of 30 s. Built once per test session."""
    from kinesics.synth.scripted import builtin_scenario

    out = tmp_path_factory.mktemp("scenario") / "interest"
    return builtin_scenario("interest", out, seed=3, n_takes=3, seconds=30.0)


@pytest.fixture(scope="session")
def interest_model(interest_capture, tmp_path_factory):
    """A ListenerModel trained on :func:`interest_capture` (40 codes to keep it quick), and the
    path of its saved file."""
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel

    model = ListenerModel(n_codes=40, n_shifts=20).fit(load_capture(interest_capture))
    path = tmp_path_factory.mktemp("model") / "interest.kin"
    model.save(path)
    return model, path


def pytest_configure(config) -> None:
    """Every test (and every command a test starts) gets a cache folder of its own session, so
    that nothing a user's cache remembers (:mod:`kinesics.cache`) decides a test."""
    import tempfile

    if "KINESICS_TEST_CACHE" not in os.environ:
        config._kinesics_cache = tempfile.mkdtemp(prefix="kinesics-test-cache.")
        os.environ["KINESICS_TEST_CACHE"] = config._kinesics_cache
        os.environ["XDG_CACHE_HOME"] = config._kinesics_cache


def pytest_unconfigure(config) -> None:
    import shutil

    folder = getattr(config, "_kinesics_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
