"""Start-up cost of the command line, as ratios against ``python -c "import numpy"``.

    python benchmarks/bench_startup.py [--runs 3] [--model M.kin] [--speech S.wav]

Times whole processes (best of ``--runs``, wall clock) in one run, so that the ratios hold on a
busy machine too: ``import numpy``, ``import kinesics``, ``import kinesics.model``,
``kinesics --help``, ``kinesics info MODEL`` and ``kinesics generate MODEL SPEECH`` on 60 s of
speech (as a multiple of real time). Without ``--model`` it trains a small model on a built-in
scenario first (not timed); without ``--speech`` it writes 60 s of synthetic speech. Also lists
which heavy modules each import pulls in.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEAVY = ("scipy.signal", "scipy.sparse", "sklearn", "matplotlib", "starlette", "parselmouth")
#: As a user runs it: byte-code caching on (a development shell may turn it off).
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def best(cmd: list[str], runs: int) -> float:
    out = []
    subprocess.run(cmd, check=True, capture_output=True, env=ENV)  # warm: caches, byte code
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       env=ENV)
        out.append(time.perf_counter() - t0)
    return min(out)


def heavy_modules(code: str) -> list[str]:
    probe = f"{code}\nimport sys, json\nprint(json.dumps(sorted(m for m in sys.modules if " \
            f"m in {HEAVY!r})))"
    r = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                       text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--model", default=None)
    ap.add_argument("--speech", default=None)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_startup."))
    model = args.model
    if model is None:
        from kinesics.capture import load_capture
        from kinesics.model import ListenerModel
        from kinesics.synth.scripted import builtin_scenario

        cap = builtin_scenario("interest", tmp / "cap", seed=1, n_takes=3, seconds=30.0)
        model = str(tmp / "m.kin")
        ListenerModel().fit(load_capture(cap)).save(model)
    speech = args.speech
    if speech is None:
        from kinesics.synth.speech import synthesize_script, write_wav

        s = synthesize_script([("varied", 30.0), ("monotonous", 30.0)], seed=5)
        speech = str(tmp / "speech.wav")
        write_wav(speech, s.samples, s.sample_rate)
    import soundfile as sf

    audio_s = sf.info(speech).duration
    py, kin = sys.executable, [sys.executable, "-m", "kinesics"]
    base = best([py, "-c", "import numpy"], args.runs)
    rows = [
        ("import kinesics", best([py, "-c", "import kinesics"], args.runs), 3.0),
        ("import kinesics.model", best([py, "-c", "import kinesics.model"], args.runs), None),
        ("kinesics --help", best([*kin, "--help"], args.runs), 3.0),
        ("kinesics info MODEL", best([*kin, "info", model], args.runs), 5.0),
    ]
    gen = best([*kin, "generate", model, speech, "--out", str(tmp / "out.bvh")], args.runs)
    print(f"python -c 'import numpy': {base:.3f} s (the unit below), best of {args.runs}")
    print(f"{'command':<28} {'seconds':>8} {'x numpy':>8} {'bar':>6}")
    for name, t, bar in rows:
        limit = f"<= {bar:g}x" if bar else ""
        print(f"{name:<28} {t:8.3f} {t / base:8.2f} {limit:>6}")
    label = f"kinesics generate ({audio_s:.0f} s)"
    print(f"{label:<28} {gen:8.3f} {'':>8}   "
          f"{audio_s / gen:.0f}x real time (bar >= 100x)")
    for code in ("import kinesics", "import kinesics.model",
                 "import kinesics.cli; kinesics.cli.build_parser()"):
        print(f"heavy modules after {code!r}: {heavy_modules(code) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
