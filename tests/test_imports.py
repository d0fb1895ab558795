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
