"""The demo: the whole method on built-in data, with nothing to download.

For each built-in scenario (:data:`kinesics.synth.SCENARIOS`: ``interest``, ``exercise``,
``anger``) :func:`run_demo`

1. builds a training capture (synthetic speech, the scenario's scripted listener, procedural
   motion of the built-in figure),
2. trains a :class:`~kinesics.model.ListenerModel` on it and saves it,
3. synthesises *new* speech (other seeds, other style sequences), answers it with the training
   capture's resolved rule (so the correct response is known) and writes a test capture,
4. generates the responses to the new speech with the ``value``, ``greedy`` and ``random``
   policies as BVH files (the same streaming path as ``kinesics generate``),
5. evaluates them against the known answer (:func:`~kinesics.evaluation.evaluate_split`) and
   writes a report.

Layout of ``out``::

    OUT/SCENARIO/train/      training capture (BVH + WAV + answers)
    OUT/SCENARIO/test/       new speech, with the known answer realised as motion
    OUT/SCENARIO/model.kin   the trained model
    OUT/SCENARIO/responses/  TAKE.POLICY.bvh generated for the new speech
    OUT/SCENARIO/report/     report.json + report.html
    OUT/summary.json         the table
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.fileio import atomic_write

__all__ = ["format_demo_table", "run_demo"]

POLICIES = ("value", "greedy", "random")


def _new_speech(name: str, n: int, seconds: float, seed: int):
    """``n`` new synthetic takes of scenario ``name`` (seeds disjoint from the training ones)."""
    from kinesics.synth.scripted import scenario_script
    from kinesics.synth.speech import synthesize_script

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4242]))
    out = []
    for i in range(n):
        script = scenario_script(name, seconds, rng, start=i + 1)
        out.append((f"{name}_new_{i:02d}",
                    synthesize_script(script, seed=int(rng.integers(0, 2**31 - 1)))))
    return out


def run_demo(out: str | os.PathLike, seconds: float = 60.0, seed: int = 0,
             scenarios: Sequence[str] | None = None, n_train: int = 3, n_test: int = 2,
             n_seeds: int = 3, settings=None,
             progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the demo into folder ``out`` (created; existing demo folders are replaced).

    Parameters
    ----------
    out : path
        Output folder.
    seconds : float
        Length of every synthetic take (training and new speech), seconds.
    seed : int
        Seed of the speech, the motion, the model and the controllers.
    scenarios : sequence of str, optional
        Default: every built-in scenario.
    n_train, n_test : int
        Training takes and new-speech takes per scenario.
    n_seeds : int
        Controller seeds per policy in the evaluation.
    settings : TrainSettings, optional
        Model training settings (default ``TrainSettings(seed=seed)``).
    progress : callable, optional

    Returns
    -------
    dict
        ``rows`` (per scenario: posture share and nod F1 per policy and for the real motion,
        the posture chance, the model's features, seconds), ``out``, ``seconds``.
    """
    from kinesics.capture import load_capture
    from kinesics.evaluation.report import write_report
    from kinesics.evaluation.run import evaluate_split
    from kinesics.model import ListenerModel, TrainSettings, generate_file
    from kinesics.synth import SCENARIOS, build_capture, builtin_scenario, load_answer
    from kinesics.synth.rules import ResponseRule

    say = progress or (lambda m: None)
    names = list(scenarios) if scenarios is not None else list(SCENARIOS)
    for n in names:
        if n not in SCENARIOS:
            raise KinesicsError(f"unknown scenario {n!r}; built-in: {', '.join(SCENARIOS)}")
    if not (np.isfinite(seconds) and seconds >= 10):
        raise KinesicsError(f"seconds must be at least 10 (one take), got {seconds!r}")
    if n_train < 2 or n_test < 1:
        raise KinesicsError("the demo needs at least 2 training takes and 1 test take")
    root = Path(out)
    if root.exists() and not root.is_dir():
        raise KinesicsError(f"{root} exists and is not a folder")
    root.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    rows = []
    for name in names:
        t0 = time.perf_counter()
        d = root / name
        d.mkdir(exist_ok=True)
        say(f"{name}: building the training capture ({n_train} takes x {seconds:g} s)")
        train = builtin_scenario(name, d / "train", seed=seed, n_takes=n_train,
                                 seconds=seconds, overwrite=True)
        cap = load_capture(train)
        say(f"{name}: training the model")
        s = settings if settings is not None else TrainSettings(seed=seed)
        model = ListenerModel(s).fit(cap, progress=lambda m, n=name: say(f"{n}:   {m}"))
        model.save(d / "model.kin")
        _, meta = load_answer(train, cap.takes[0].name)
        rule = ResponseRule.from_dict(meta["rule"])  # resolved over the training takes
        say(f"{name}: new speech ({n_test} takes), answered by the training rule")
        test = build_capture(d / "test", _new_speech(name, n_test, seconds, seed), rule=rule,
                             seed=seed + 1, overwrite=True,
                             notes=f"demo: new speech for scenario {name!r}")
        resp = d / "responses"
        resp.mkdir(exist_ok=True)
        runtime = model.compile()
        for wav in sorted(Path(test).glob("*.wav")):
            for pol in POLICIES:
                generate_file(runtime, wav, resp / f"{wav.stem}.{pol}.bvh", policy=pol,
                              seed=seed)
        say(f"{name}: evaluating")
        rep = evaluate_split(train, test, seed=seed, model=model, n_seeds=n_seeds,
                             progress=lambda m, n=name: say(f"{n}: {m}"))
        write_report(rep, d / "report")
        f = rep["figures"]

        def mean(row, key, f=f):
            return f[row][key]["mean"]

        rows.append({
            "scenario": name,
            "posture_bacc": {r: rep["pooled"].get(r, {}).get("posture_bacc")
                             for r in ("real", *POLICIES)},
            "posture_share": {r: mean(r, "posture_share") for r in ("real", *POLICIES)},
            "posture_chance": {r: mean(r, "posture_chance") for r in POLICIES},
            "nod_f1_chance": mean("value", "nod_f1_chance"),
            "nod_f1": {r: mean(r, "nod_f1") for r in ("real", *POLICIES)},
            "features": [x["name"] for x in model.summary()["features"]],
            "report": str(d / "report" / "report.html"),
            "seconds": time.perf_counter() - t0,
        })
        say(f"{name}: done in {rows[-1]['seconds']:.1f} s")
    result = {"out": str(root), "take_seconds": float(seconds), "seed": int(seed),
              "n_train": n_train, "n_test": n_test, "n_seeds": n_seeds, "rows": rows,
              "seconds": time.perf_counter() - t_all}
    from kinesics.fileio import clean_json

    with atomic_write(root / "summary.json", "w", encoding="utf-8") as fh:
        fh.write(json.dumps(clean_json(result), indent=1, allow_nan=False))
    return result


def format_demo_table(result: dict[str, Any]) -> str:
    """The demo's table: per scenario, the posture's balanced accuracy and nod F1 per policy
    (and for the real motion)."""
    def n(x):
        return "   -" if x is None else f"{x:.2f}"

    head = (f"{'scenario':<10} | {'right posture (balanced accuracy)':^29} | "
            f"{'nod F1 (+-0.5 s)':^36}")
    sub = (f"{'':<10} | {'value':>6} {'greedy':>6} {'random':>6} {'real':>6}  | "
           f"{'value':>6} {'greedy':>6} {'random':>6} {'timing':>6} {'real':>6}")
    lines = [head, sub, "-" * len(sub)]
    for r in result["rows"]:
        pb, nf = r["posture_bacc"], r["nod_f1"]
        lines.append(f"{r['scenario']:<10} | {n(pb['value']):>6} {n(pb['greedy']):>6} "
                     f"{n(pb['random']):>6} {n(pb['real']):>6}  | {n(nf['value']):>6} "
                     f"{n(nf['greedy']):>6} {n(nf['random']):>6} {n(r['nod_f1_chance']):>6} "
                     f"{n(nf['real']):>6}")
    lines.append(f"({result['n_test']} new-speech takes x {result['take_seconds']:g} s per "
                 f"scenario, {result['n_seeds']} seeds per policy; balanced accuracy = mean "
                 f"per-posture recall over all held-out frames (1/K for K postures: a "
                 f"character that ignores the voice); "
                 f"timing = random nod times at the value policy's nod rate; real = the "
                 f"scripted answer realised as motion; {result['seconds']:.0f} s in all; files "
                 f"in {result['out']})")
    return "\n".join(lines)
