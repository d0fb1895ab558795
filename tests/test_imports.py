"""Start-up stays cheap: the heavy libraries are imported by the commands that use them, not
by ``import kinesics``, ``import kinesics.model``, ``kinesics --help`` or ``kinesics info``."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy.signal", "scipy.sparse", "scipy.stats", "sklearn", "matplotlib", "starlette",
         "uvicorn", "parselmouth")


def _loaded_after(code: str) -> list[str]:
    probe = (f"{code}\nimport sys, json\nprint(json.dumps(sorted({{m.split('.')[0] if "
             f"m.split('.')[0] != 'scipy' else '.'.join(m.split('.')[:2]) for m in sys.modules"
             f"}} & set({HEAVY!r}))))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_package_and_the_model_module_import_no_heavy_library():
    assert _loaded_after("import kinesics") == []
    assert _loaded_after("import kinesics.model") == []
    assert _loaded_after("import kinesics.graph, kinesics.learn, kinesics.runtime, "
                         "kinesics.capture, kinesics.audio, kinesics.synth, "
                         "kinesics.evaluation, kinesics.serve") == []


def test_help_and_info_import_no_heavy_library(interest_model):
    _, path = interest_model
    help_code = ("import contextlib, io\nfrom kinesics.cli import main\n"
                 "with contextlib.redirect_stdout(io.StringIO()):\n    main(['--help'])")
    assert _loaded_after(help_code) == []
    info_code = ("import contextlib, io\nfrom kinesics.cli import main\n"
                 "with contextlib.redirect_stdout(io.StringIO()):\n"
                 f"    assert main(['info', {str(path)!r}]) == 0")
    assert _loaded_after(info_code) == []


def test_lazy_exports_still_give_every_public_name():
    import importlib

    for pkg in ("graph", "learn", "runtime", "capture", "audio", "synth", "evaluation"):
        mod = importlib.import_module(f"kinesics.{pkg}")
        for name in mod.__all__:
            assert getattr(mod, name) is not None, (pkg, name)
        assert set(mod.__all__) <= set(dir(mod))


def test_generate_imports_only_what_it_plays_with(interest_model, tmp_path):
    """``generate`` at 16 kHz needs Praat, numpy and soundfile: no scipy (no resampling),
    no ``numpy.ma`` (``np.median`` and ``np.unique`` pull it in: 16 ms of every run)."""
    from kinesics.synth.speech import synthesize_script, write_wav

    _, path = interest_model
    s = synthesize_script([("varied", 3.0)], seed=2)
    write_wav(tmp_path / "s.wav", s.samples, s.sample_rate)
    code = ("import contextlib, io, sys, json\nfrom kinesics.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['generate', {str(path)!r}, {str(tmp_path / 's.wav')!r}, "
            f"'--out', {str(tmp_path / 'o.bvh')!r}]) == 0\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('scipy', 'sklearn', 'matplotlib', 'starlette') or m == 'numpy.ma')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert s.sample_rate == 16000
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []
