"""Built-in listeners: what ``kinesics serve`` plays when it is given no model.

Three scripted listeners, trained on first use from what the project ships (the built-in
procedural figure answering synthetic speech, as ``kinesics demo`` builds it) and cached in
the user's cache folder (``$XDG_CACHE_HOME/kinesics``, else ``~/.cache/kinesics``):

- ``interested``: leans in while the speaker's pitch varies, slumps and fidgets while it is
  flat, nods after a pitch fall followed by a pause (the demo's ``interest`` scenario);
- ``bored``: slumped; sits up (no further) only while the pitch varies, fidgets while it is
  flat, nods seldom (every 6 s at most);
- ``irritable``: leans back, away from a high (angry) voice, comes forward while it is low
  and calm, nods after falls and pauses (the demo's ``anger`` scenario).

The cache entry is named by a key of the software version, the model format version and every
setting used to make the listeners, so a stale entry is never used: it is rebuilt beside the
old one. An entry is built in a temporary folder and renamed into place (atomic), so a
killed first start leaves no half-written listener.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from kinesics.cache import cache_root
from kinesics.errors import KinesicsError

__all__ = ["LISTENERS", "builtin_listeners", "cache_root"]

#: The built-in listeners in the order they are seated: name -> (scenario of the speech heard
#: in training, description).
LISTENERS: dict[str, tuple[str, str]] = {
    "interested": ("interest", "leans in while the pitch varies, nods after falls and pauses"),
    "bored": ("interest", "slumped, sits up only for a lively voice, fidgets, nods seldom"),
    "irritable": ("anger", "leans back from a high, angry voice, nods after falls and pauses"),
}

#: How each listener is made (part of the cache key): takes, seconds per take, model size.
SETTINGS = {"takes": 3, "seconds": 30.0, "n_codes": 40, "n_shifts": 20, "seed": 0, "fps": 30.0}


def _rule(name: str):
    from dataclasses import replace

    from kinesics.synth.rules import FidgetRule, NodRule, PostureRule, ResponseRule
    from kinesics.synth.scripted import scenario_rule

    if name == "interested":
        return scenario_rule("interest")
    if name == "irritable":
        return replace(scenario_rule("anger"), name="irritable")
    base = scenario_rule("interest")
    return ResponseRule(
        "bored",
        posture=PostureRule(feature="pitch_var", log=True, high_state=0, low_state=-1,
                            initial=-1, split="two_means", gap_low=0.6, gap_high=0.6,
                            hysteresis=0.0, smooth_s=1.5, delay_s=0.8, min_dwell_s=2.0,
                            min_voiced_share=0.2),
        nods=NodRule(fall_st=2.5, fall_window_s=0.3, min_pause_s=0.3, delay_s=0.8,
                     refractory_s=6.0),
        fidget=base.fidget if base.fidget is not None else FidgetRule(feature="pitch_var",
                                                                      log=True))


def _key() -> str:
    import kinesics
    from kinesics.model import MODEL_VERSION

    text = json.dumps({"kinesics": kinesics.__version__, "model_format": MODEL_VERSION,
                       "settings": SETTINGS, "listeners": list(LISTENERS),
                       "rules": {n: repr(_rule(n)) for n in LISTENERS}}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _train(name: str, folder: Path, say: Callable[[str], None]) -> Path:
    import numpy as np

    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel
    from kinesics.synth.scripted import build_capture, scenario_script
    from kinesics.synth.speech import synthesize_script

    scenario = LISTENERS[name][0]
    s = SETTINGS
    rng = np.random.default_rng(np.random.SeedSequence([int(s["seed"]), 7]))
    speech = []
    for i in range(int(s["takes"])):
        script = scenario_script(scenario, float(s["seconds"]), rng, start=i)
        speech.append((f"{name}_{i:02d}",
                       synthesize_script(script, seed=int(rng.integers(0, 2**31 - 1)))))
    cap = build_capture(folder / f"{name}-capture", speech, rule=_rule(name), fps=s["fps"],
                        seed=int(s["seed"]), notes=f"built-in listener {name!r}")
    model = ListenerModel(n_codes=int(s["n_codes"]), n_shifts=int(s["n_shifts"]),
                          seed=int(s["seed"])).fit(load_capture(cap))
    path = folder / f"{name}.kin"
    model.save(path)
    shutil.rmtree(cap, ignore_errors=True)
    return path


def builtin_listeners(progress: Callable[[str], None] | None = None,
                      root: str | os.PathLike | None = None) -> tuple[list[Path], str]:
    """The built-in listeners' model files, trained now when the cache holds none of this
    version (about 15-20 s per listener on one core).

    Parameters
    ----------
    progress : callable, optional
        Told what is being done (a line per step).
    root : path, optional
        Cache folder (default :func:`cache_root`).

    Returns
    -------
    paths : list of Path
        One model file per listener of :data:`LISTENERS`, in that order.
    origin : str
        ``"cache"`` (found) or ``"trained"`` (made now).
    """
    say = progress or (lambda m: None)
    base = Path(root) if root is not None else cache_root()
    entry = base / f"listeners-{_key()}"
    paths = [entry / f"{n}.kin" for n in LISTENERS]
    if all(p.is_file() for p in paths):
        return paths, "cache"
    try:
        base.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".listeners-", dir=base))
    except OSError as exc:
        raise KinesicsError(f"cannot write the built-in listeners' cache at {base} "
                            f"({exc.strerror}); set XDG_CACHE_HOME to a writable folder") \
            from None
    try:
        t0 = time.perf_counter()
        for i, name in enumerate(LISTENERS):
            say(f"training built-in listener {i + 1}/{len(LISTENERS)} ({name}) from synthetic "
                f"speech and the procedural figure ({time.perf_counter() - t0:.0f} s so far; "
                "only on first use)")
            _train(name, tmp, say)
        try:
            os.replace(tmp, entry)
        except OSError:
            if not all(p.is_file() for p in paths):  # another process did not win the race
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return paths, "trained"
