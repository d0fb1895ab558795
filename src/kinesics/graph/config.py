"""Parameters of motion-graph construction."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from kinesics.errors import GraphError


@dataclass(frozen=True)
class GraphConfig:
    """How a motion graph is built. Every length is in seconds or relative to the data.

    Parameters
    ----------
    blend_s : float
        Length of a transition's blend clip in seconds; ``blend_frames = max(2, round(blend_s *
        fps))``. 0.67 s: with the shorter 0.33 s blends a responsive character's motion was
        50 % jerkier than the real motion (the jerk of a blend falls with the square of its
        length); at 0.67 s it is within 20 % (benchmarks/bench_listener.py).
    min_clip_s : float
        Minimum time between two nodes of one take (nodes closer than this are not created;
        the better transition wins), so every continuation clip lasts at least this long.
    exclude_s : float
        No transition between two frames of the same take less than this many seconds apart
        ("nearly the same place").
    threshold_quantile : float
        The transition threshold is ``threshold_factor`` times this quantile of the per-frame
        nearest-neighbour distances (each sampled frame's distance to its most similar frame
        outside its own exclusion window). Unit-free: it follows the data's own distances.
    threshold_factor : float
        Multiplier on that quantile.
    threshold_floor_deg : float or None
        The threshold across takes never falls below the distance of a pose whose every joint
        is off by this many degrees (``sum(joint weights) * radians(deg)^2``; velocity
        mismatch counts as the pose drift it causes over ``tau``, translations relative to
        the skeleton's size), a mismatch a blend of ``blend_s`` hides. The quantile alone is
        unit-free and shrinks as the corpus gets denser: with near-copies of the same motion
        (augmented variants, repeated performances) every frame's nearest neighbour is its
        own copy, and the threshold fell from 0.128 on the 60k real ReActIdle frames to 0.004
        on 243k frames of time-warped, noisy variants of them, which then split into one
        component per person (11 % of the frames kept). With the floor the threshold does not
        shrink with density. 5 degrees is below the quantile rule on the real corpus (its
        threshold 0.128 is 7.9 degrees), so that graph is unchanged. It applies across takes
        (near-copies kept as separate takes); the threshold within a take and the single
        threshold of a one-take graph keep the quantile rule. ``None``: no floor.
    coverage_floor_deg : float or None
        The same floor for the coverage bound across takes (its 0.281 on the real corpus is
        11.7 degrees).
    threshold_neighbours : str
        ``"per_kind"`` (default): with several takes there are two thresholds, one for pairs
        across takes (from each sampled frame's nearest neighbour in the other takes) and one
        for pairs within a take (nearest neighbour in its own take, outside the exclusion
        window), so that takes get connected although idle motion has near-duplicates within a
        take that would set a single threshold far lower. ``"any"``: one threshold from the
        nearest neighbour anywhere (always so for a single take).
    threshold_sample : int
        How many evenly spaced frames the nearest-neighbour distances are measured on.
    coverage_quantile : float or None
        The relaxed *coverage bound*: ``threshold_factor`` times this quantile of the same
        nearest-neighbour distances (per kind, like the threshold; never below it). After the
        first pruning, the coverage pass (see :func:`kinesics.graph.build_graph`) matches the
        places the pruned graph misses or plays only in long clips with their nearest frames in
        the part it keeps, and adds the transitions below this bound that pass the pop filter:
        a way into the first frames of every take whose kept part starts late (or that has no
        part at all, like a take far from the others), a way out of its last frames, and a
        decision in every stretch longer than ``max_clip_s`` without a node. ``None`` switches
        the pass off (the graph is then the plain thresholded one, pruned).
    max_clip_s : float
        The longest time between decision points (nodes) the coverage pass accepts where it
        can do better: stretches of a take longer than this without a node get nodes where a
        transition below the coverage bound exists (``min_clip_s`` still holds). Also the
        length of the windows at a take's start and end searched first for a way in and out.
    velocity_time_s : float or None
        Time constant ``tau`` weighting velocity differences: a velocity difference ``dv`` counts
        like a pose difference ``tau * dv`` (the drift it causes over ``tau``). Default
        ``blend_s / 2``.
    position_weight : float
        Weight of translation terms (root height, root velocity in the heading frame, non-root
        translation channels), measured relative to half the skeleton size.
    joint_weights : dict of str to float, optional
        Per-joint weight overrides by joint name (the defaults are each joint's share of bone
        length that hangs below it, see :func:`kinesics.graph.features.default_joint_weights`).
    max_transitions_per_node : int
        At most this many outgoing transition edges per node (the lowest-distance ones), and
        as many again from the coverage pass.
    pop_quantile : float or None
        A transition is dropped when its blend (with the steps into and out of it) turns a
        joint faster per frame than this quantile of the takes' own per-frame rotation changes,
        or moves the root faster than the takes ever do. ``None`` switches the check off.
    block_size : int
        Frames per block side in the distance pass (memory ~ ``4 * block_size**2`` bytes).
    dtype : str
        ``"float32"`` (fast GEMM screen) or ``"float64"``.
    screen_rank_tol : float
        The screen's embedding is projected onto the directions whose variance exceeds this
        fraction of the largest (an orthogonal projection: distances change by at most that
        order and never grow, so the screen stays a lower bound of the exact distance).
    search : str
        How the local minima (the candidate transitions) are found. ``"exact"``: every pair of
        frames is scored (blocks of the upper triangle), ``O(F^2)``. ``"candidates"``: only the
        ``candidate_windows`` nearest windows of ``min_clip_s`` frames of every window are
        searched, exactly (:mod:`kinesics.graph.search`), ``O(F log F)``; it finds the exact
        build's transitions, which the thinning takes from a few nearest windows anyway.
        ``"auto"`` (default): exact below ``exact_below_frames`` frames, where it is faster.
    exact_below_frames : int
        ``search="auto"`` builds exactly below this many frames.
    candidate_windows : int
        Windows searched per window by the candidate search (``M``; at least twice the
        ``2 * max_transitions_per_node`` destination windows the thinning keeps per window).
        512 (default) finds 99.7 % of the window pairs of the exact build's transitions on the
        60k-frame ReActIdle corpus, 256 only 98.1 %.
    index_dims : int
        Leading principal coordinates of the candidate search's k-d tree over the window
        centres (an orthogonal projection: never an overestimate; the lists are then re-ranked
        by the full screen).
    copy_quantile : float or None
        Near-duplicates: two windows whose motion keeps closer than ``tau`` for twice
        ``exclude_s`` before and after are copies (augmented variants of one take, a
        performance repeated in a joined take) and are treated like frames of one take closer
        than ``exclude_s``: no transitions, thresholds and coverage partners from the other
        motion. ``tau`` is this quantile of the distance a take's own motion moves in
        ``exclude_s`` (:func:`kinesics.graph.search.copy_tolerance`). ``None``: no copies.
    """

    blend_s: float = 0.67
    min_clip_s: float = 0.5
    exclude_s: float = 2.0
    threshold_quantile: float = 0.75
    threshold_factor: float = 1.0
    threshold_neighbours: str = "per_kind"
    threshold_sample: int = 1024
    coverage_quantile: float | None = 0.95
    max_clip_s: float = 1.0
    velocity_time_s: float | None = None
    position_weight: float = 1.0
    joint_weights: dict[str, float] | None = field(default=None, hash=False)
    max_transitions_per_node: int = 8
    pop_quantile: float | None = 0.999
    block_size: int = 4096
    dtype: str = "float32"
    screen_rank_tol: float = 1e-9
    search: str = "auto"
    exact_below_frames: int = 150_000
    candidate_windows: int = 512
    index_dims: int = 32
    copy_quantile: float | None = 0.5
    threshold_floor_deg: float | None = 5.0
    coverage_floor_deg: float | None = 8.0

    def __post_init__(self) -> None:
        def positive(name: str, allow_zero: bool = False) -> None:
            v = getattr(self, name)
            ok = isinstance(v, int | float) and (v >= 0 if allow_zero else v > 0)
            if not ok:
                raise GraphError(f"GraphConfig.{name} must be a positive number, got {v!r}")

        for name in ("blend_s", "threshold_factor", "position_weight", "max_clip_s"):
            positive(name)
        for name in ("min_clip_s", "exclude_s"):
            positive(name, allow_zero=True)
        if not 0.0 < float(self.threshold_quantile) <= 1.0:
            raise GraphError("GraphConfig.threshold_quantile must be in (0, 1], got "
                             f"{self.threshold_quantile!r}")
        if self.coverage_quantile is not None and not (
                float(self.threshold_quantile) <= float(self.coverage_quantile) <= 1.0):
            raise GraphError("GraphConfig.coverage_quantile must be in [threshold_quantile, 1] "
                             f"or None, got {self.coverage_quantile!r} (threshold_quantile "
                             f"{self.threshold_quantile!r})")
        if not float(self.max_clip_s) >= float(self.min_clip_s):
            raise GraphError(f"GraphConfig.max_clip_s must be >= min_clip_s "
                             f"({self.min_clip_s!r}), got {self.max_clip_s!r}")
        if self.pop_quantile is not None and not 0.0 < float(self.pop_quantile) <= 1.0:
            raise GraphError(f"GraphConfig.pop_quantile must be in (0, 1] or None, got "
                             f"{self.pop_quantile!r}")
        if self.velocity_time_s is not None:
            positive("velocity_time_s", allow_zero=True)
        for name in ("threshold_sample", "max_transitions_per_node", "block_size",
                     "exact_below_frames", "candidate_windows", "index_dims"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise GraphError(f"GraphConfig.{name} must be a positive integer, got {v!r}")
        if self.threshold_neighbours not in ("per_kind", "any"):
            raise GraphError("GraphConfig.threshold_neighbours must be 'per_kind' or 'any', "
                             f"got {self.threshold_neighbours!r}")
        if not 0.0 <= float(self.screen_rank_tol) < 1.0:
            raise GraphError("GraphConfig.screen_rank_tol must be in [0, 1), got "
                             f"{self.screen_rank_tol!r}")
        if self.search not in ("auto", "exact", "candidates"):
            raise GraphError("GraphConfig.search must be 'auto', 'exact' or 'candidates', got "
                             f"{self.search!r}")
        for name in ("threshold_floor_deg", "coverage_floor_deg"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and 0.0 <= v <= 90.0):
                raise GraphError(f"GraphConfig.{name} must be an angle in [0, 90] degrees or "
                                 f"None, got {v!r}")
        if self.copy_quantile is not None and not 0.0 < float(self.copy_quantile) <= 1.0:
            raise GraphError(f"GraphConfig.copy_quantile must be in (0, 1] or None, got "
                             f"{self.copy_quantile!r}")
        if self.dtype not in ("float32", "float64"):
            raise GraphError(f"GraphConfig.dtype must be 'float32' or 'float64', got "
                             f"{self.dtype!r}")
        if self.joint_weights is not None:
            for k, v in self.joint_weights.items():
                if not isinstance(v, int | float) or v < 0:
                    raise GraphError(f"joint weight of {k!r} must be a number >= 0, got {v!r}")

    @property
    def tau_s(self) -> float:
        """The velocity time constant in seconds."""
        return self.blend_s / 2 if self.velocity_time_s is None else float(self.velocity_time_s)

    def search_for(self, n_frames: int) -> str:
        """``"exact"`` or ``"candidates"``: the search a build of ``n_frames`` frames uses."""
        if self.search != "auto":
            return self.search
        return "exact" if n_frames < self.exact_below_frames else "candidates"

    def blend_frames(self, fps: float) -> int:
        """Blend length in frames at ``fps``."""
        return max(2, int(round(self.blend_s * fps)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (for graph files)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GraphConfig:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        GraphError
            Unknown keys (a newer kinesics wrote them) or values of the wrong kind.
        """
        from kinesics.fileio import settings_from_dict

        return settings_from_dict(cls, d, "graph settings", GraphError)
