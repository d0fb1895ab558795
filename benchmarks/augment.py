"""Long corpora of real-looking motion from the shared ReActIdle clips, without new downloads.

Every output take joins several *variants* of shared clips; a variant is a clip

* mirrored left/right (every other variant; joints named ``*.L`` / ``*.R`` swap, the motion is
  reflected in the body's sagittal plane),
* time-warped by a smooth random speed between 0.9x and 1.1x (a new speed every 2-6 s),
* with small rotation noise on every joint (a smooth random rotation of up to ``noise_deg``
  degrees, changing over 1-3 s, so that velocities stay those of motion, not of jitter),

and the variants of one person's clips are joined end to end into a take, each put on the
floor where the last one ends (heading and position) and cross-faded over ``join_s``. So a
million frames are motion a person could have made, not copies; a variant stays close to its
source clip, which is what augmented corpora look like (the graph build must cope with such
near-duplicates).

Usage::

    .venv/bin/python benchmarks/augment.py --frames 1000000 --out DIR [--seed 0]

writes ``DIR/augNNNN.bvh``; :func:`augmented_takes` gives the same takes in memory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kinesics.graph.blend import alignment, smoothstep, turn_root  # noqa: E402
from kinesics.motion import Motion, quat  # noqa: E402


def mirror(m: Motion) -> Motion:
    """``m`` reflected in the plane x = 0 of the file, left and right joints swapped.

    A rotation ``(w, x, y, z)`` reflected in that plane is ``(w, x, -y, -z)``; translations
    change the sign of x. Joints ``NAME.L`` and ``NAME.R`` exchange their channels (the
    skeleton itself is kept: its two sides are mirror images up to a few millimetres).
    """
    names = m.skeleton.names
    perm = np.arange(len(names))
    for j, n in enumerate(names):
        for a, b in ((".L", ".R"), (".R", ".L"), ("_l", "_r"), ("_r", "_l")):
            if n.endswith(a) and n[: -len(a)] + b in names:
                perm[j] = names.index(n[: -len(a)] + b)
    t = np.array(m.translations[:, perm])
    r = np.array(m.rotations[:, perm])
    t[..., 0] *= -1.0
    r[..., 2] *= -1.0
    r[..., 3] *= -1.0
    return Motion(m.skeleton, t, r, m.fps)


def _smooth_noise(rng: np.random.Generator, n: int, shape: tuple[int, ...], lo_s: float,
                  hi_s: float, fps: float) -> np.ndarray:
    """Smooth random curves ``(n, *shape)`` in [-1, 1]: knots every lo_s..hi_s seconds, cubic
    smoothstep between them."""
    out = np.empty((n,) + shape)
    t = 0
    prev = rng.uniform(-1, 1, size=shape)
    while t < n:
        span = max(2, int(rng.uniform(lo_s, hi_s) * fps))
        nxt = rng.uniform(-1, 1, size=shape)
        w = smoothstep(span).reshape((span,) + (1,) * len(shape))
        stop = min(n, t + span)
        out[t:stop] = (prev + (nxt - prev) * w)[: stop - t]
        prev, t = nxt, stop
    return out


def variant(m: Motion, rng: np.random.Generator, mirrored: bool, warp: float = 0.1,
            noise_deg: float = 1.5) -> Motion:
    """One variant of clip ``m``: optionally mirrored, time-warped by up to ``warp`` (a share
    of the speed), and with smooth rotation noise of up to ``noise_deg`` degrees per joint."""
    if mirrored:
        m = mirror(m)
    fps = m.fps
    # speed curve in [1 - warp, 1 + warp]; source time advances by speed / fps per frame
    n_guess = int(m.n_frames / (1.0 - warp)) + 2
    speed = 1.0 + warp * _smooth_noise(rng, n_guess, (), 2.0, 6.0, fps)
    src_t = np.concatenate(([0.0], np.cumsum(speed[:-1]))) / fps
    n = int(np.searchsorted(src_t, (m.n_frames - 1) / fps, side="right"))
    out = m.sample(src_t[:n])
    J = m.n_joints
    axis_angle = np.radians(noise_deg) * _smooth_noise(rng, n, (J, 3), 1.0, 3.0, fps)
    r = quat.normalize(quat.mul(out.rotations, quat.from_rotvec(axis_angle / np.sqrt(3.0))))
    return Motion(m.skeleton, np.array(out.translations), r, fps)


def join(parts: list[Motion], join_s: float = 1.0) -> Motion:
    """Clips end to end: each is turned and moved on the floor so that its first frame stands
    near where the previous clip ends, and the two are cross-faded over ``join_s``
    (the last ``k`` frames of one with the first ``k`` of the next, smoothstep weights; the
    next clip's first frame is put where the cross-fade starts)."""
    fps = parts[0].fps
    k = max(2, int(round(join_s * fps)))
    t = np.array(parts[0].translations)
    r = np.array(parts[0].rotations)
    for p in parts[1:]:
        pt, pr = np.array(p.translations), np.array(p.rotations)
        kk = min(k, len(t) - 1, len(pt) - 1)
        # the next clip's first frame stands where the cross-fade starts
        both_t = np.concatenate((t[-kk:][:1, 0], pt[:1, 0]))
        both_r = np.concatenate((r[-kk:][:1, 0], pr[:1, 0]))
        yaw, shift = alignment(both_t, both_r, np.array([0]), np.array([1]))
        turn_root(pt, pr, float(yaw[0]), shift[0])
        a = smoothstep(kk)[:, None, None]
        mt = (1 - a) * t[-kk:] + a * pt[:kk]
        q1 = pr[:kk] * np.where(np.sum(pr[:kk] * r[-kk:], axis=-1, keepdims=True) < 0, -1, 1)
        mr = quat.slerp(r[-kk:], q1, a[..., 0])
        t = np.concatenate((t[:-kk], mt, pt[kk:]))
        r = np.concatenate((r[:-kk], mr, pr[kk:]))
    return Motion(parts[0].skeleton, t, quat.normalize(r), fps)


def augmented_takes(sources: list[Motion], n_frames: int, seed: int = 0,
                    clips_per_take: int = 4, warp: float = 0.1, noise_deg: float = 1.5,
                    persons: list[str] | None = None) -> tuple[list[Motion], list[str]]:
    """Takes of ``n_frames`` frames in all, made of variants of ``sources``.

    Each take joins ``clips_per_take`` variants of the clips of one person (``persons[i]`` is
    the person of ``sources[i]``; default: every clip its own person), so that a join never
    changes the body (people differ in size: the root height alone differs by 0.3 units
    between the ReActIdle people); the persons are used round-robin in a shuffled order and
    their clips in turn, so every clip appears about equally often. Every take is on the first
    clip's skeleton. Deterministic for a seed.

    Returns
    -------
    takes : list of Motion
    names : list of str
        ``aug0000``, ``aug0001``, ...
    """
    rng = np.random.default_rng(seed)
    sk = sources[0].skeleton
    sources = [s if s.skeleton is sk else s.with_skeleton(sk) for s in sources]
    persons = [str(i) for i in range(len(sources))] if persons is None else list(persons)
    by_person = {p: [i for i, q in enumerate(persons) if q == p] for p in dict.fromkeys(persons)}
    people = list(by_person)
    takes, names, total, n_take = [], [], 0, 0
    used = dict.fromkeys(people, 0)
    order = rng.permutation(len(people))
    while total < n_frames:
        if n_take % len(people) == 0 and n_take:
            order = rng.permutation(len(people))
        who = people[int(order[n_take % len(people)])]
        parts = []
        for _ in range(clips_per_take):
            clips = by_person[who]
            src = sources[clips[used[who] % len(clips)]]
            parts.append(variant(src, rng, mirrored=bool(used[who] % 2), warp=warp,
                                 noise_deg=noise_deg))
            used[who] += 1
        take = join(parts)
        take = take[: n_frames - total] if total + take.n_frames > n_frames else take
        takes.append(take)
        names.append(f"aug{n_take:04d}")
        total += take.n_frames
        n_take += 1
    return takes, names


def shared_clips() -> tuple[list[Motion], list[str]]:
    """All shared ReActIdle clips and the person of each (the file name up to ``_``); exits
    with a message when the data is absent."""
    from kinesics.motion.bvh import read_bvh
    from tests.conftest import reactidle_files

    files = reactidle_files()
    if not files:
        sys.exit("shared ReActIdle data not found (see tests/conftest.py)")
    return [read_bvh(f) for f in files], [f.stem.split("_")[0] for f in files]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, required=True, help="frames in all")
    ap.add_argument("--out", required=True, help="folder for the BVH files")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clips-per-take", type=int, default=4)
    args = ap.parse_args()
    from kinesics.motion.bvh import write_bvh

    clips, persons = shared_clips()
    takes, names = augmented_takes(clips, args.frames, args.seed, args.clips_per_take,
                                   persons=persons)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for m, n in zip(takes, names, strict=True):
        write_bvh(m, out / f"{n}.bvh")
    print(f"wrote {len(takes)} takes, {sum(m.n_frames for m in takes)} frames to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
