"""The MotionGraph: frame store, nodes, edges, edge clips, and its file format."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError, ModelFileError
from kinesics.fileio import load_archive, save_archive
from kinesics.graph.blend import blend_clip, blend_clips
from kinesics.motion.motion import Motion
from kinesics.motion.skeleton import Skeleton

#: Edge kinds: a continuation edge follows its take, a transition edge jumps through a blend.
CONTINUATION = 0
TRANSITION = 1
FILE_KIND = "graph"
FILE_VERSION = 1


def adjacency(n_nodes: int, src: np.ndarray, kind: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-node out-edges of an edge list, and each node's continuation edge.

    Parameters
    ----------
    n_nodes : int
    src : ndarray of int, shape (E,)
        Source node of every edge.
    kind : ndarray of int, shape (E,)
        :data:`CONTINUATION` or :data:`TRANSITION`.

    Returns
    -------
    out_order : ndarray of int64, shape (E,)
        Edge ids sorted by source node (stable: edges of one node keep their order).
    out_ptr : ndarray of int64, shape (n_nodes + 1,)
        Node ``n``'s out-edges are ``out_order[out_ptr[n]:out_ptr[n + 1]]``.
    continuation : ndarray of int64, shape (n_nodes,)
        The continuation edge leaving each node, or -1 (the last node of a take).
    """
    src = np.asarray(src, dtype=np.int64)
    order = np.argsort(src, kind="stable")
    ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    np.add.at(ptr, src + 1, 1)
    cont = np.full(n_nodes, -1, dtype=np.int64)
    is_cont = np.asarray(kind) == CONTINUATION
    cont[src[is_cont]] = np.flatnonzero(is_cont)
    return order, np.cumsum(ptr), cont


class MotionGraph:
    """A motion graph over a frame store of one or more takes.

    A node is a frame of the store: "the next frame to play". An edge from node ``n`` plays a
    clip and arrives at node ``m``:

    - a continuation edge (kind 0) plays the store frames ``node_frame[n] .. node_frame[m]-1``
      of the take (the next node along it);
    - a transition edge (kind 1) plays ``blend_frames`` blend frames that mix the source frames
      ``node_frame[n] ..`` with the destination frames ``.. node_frame[m]-1``; the destination
      is first moved by the edge's alignment ``(edge_yaw, edge_shift)`` so its root continues
      the source's (see :func:`kinesics.graph.blend.blend_clip`).

    Attributes
    ----------
    skeleton : Skeleton
    fps : float
    take_names : tuple of str
    take_offsets : ndarray of int, shape (T + 1,)
        Take ``t`` is frame-store rows ``[take_offsets[t], take_offsets[t + 1])``.
    frames : Motion
        The frame store: all takes concatenated on the graph skeleton.
    node_frame : ndarray of int, shape (N,)
        Store frame of each node, increasing.
    edge_src, edge_dst : ndarray of int, shape (E,)
        Edges, sorted by source node (continuation first, then transitions by distance).
    edge_kind : ndarray of int8, shape (E,)
        0 continuation, 1 transition.
    edge_distance : ndarray, shape (E,)
        Frame distance ``D`` of a transition (0 for continuations).
    edge_frames : ndarray of int, shape (E,)
        Number of frames the edge's clip plays.
    edge_yaw : ndarray, shape (E,)
        Heading change (radians about +Y) of a transition's destination (0 for continuations).
    edge_shift : ndarray, shape (E, 2)
        Floor translation ``(x, z)`` of a transition's destination, after the yaw.
    blend_frames : int
        Length of every transition's blend clip.
    stats : dict
        Build statistics (frames, nodes, edges, share kept, seconds, threshold, ...).
    config : dict
        The :class:`GraphConfig` the graph was built with, as a dict.
    """

    def __init__(self, *, frames: Motion, take_names: tuple[str, ...], take_offsets: np.ndarray,
                 node_frame: np.ndarray, edge_src: np.ndarray, edge_dst: np.ndarray,
                 edge_kind: np.ndarray, edge_distance: np.ndarray, edge_yaw: np.ndarray,
                 edge_shift: np.ndarray, blend_frames: int, stats: dict[str, Any] | None = None,
                 config: dict[str, Any] | None = None):
        self.frames = frames
        self.skeleton: Skeleton = frames.skeleton
        self.fps = float(frames.fps)
        self.take_names = tuple(take_names)
        self.take_offsets = np.asarray(take_offsets, dtype=np.int64)
        self.node_frame = np.asarray(node_frame, dtype=np.int64)
        order = np.lexsort((edge_distance, edge_kind, edge_src))
        self.edge_src = np.asarray(edge_src, dtype=np.int64)[order]
        self.edge_dst = np.asarray(edge_dst, dtype=np.int64)[order]
        self.edge_kind = np.asarray(edge_kind, dtype=np.int8)[order]
        self.edge_distance = np.asarray(edge_distance, dtype=float)[order]
        self.edge_yaw = np.asarray(edge_yaw, dtype=float)[order]
        self.edge_shift = np.asarray(edge_shift, dtype=float).reshape(-1, 2)[order]
        self.blend_frames = int(blend_frames)
        self.edge_frames = np.where(
            self.edge_kind == CONTINUATION,
            self.node_frame[self.edge_dst] - self.node_frame[self.edge_src],
            self.blend_frames,
        ).astype(np.int64)
        self.stats = dict(stats or {})
        self.config = dict(config or {})
        N = self.node_frame.shape[0]
        self.out_order, self.out_ptr, self.continuation = adjacency(N, self.edge_src,
                                                                    self.edge_kind)
        self.node_take = np.searchsorted(self.take_offsets, self.node_frame, side="right") - 1
        self._trans = np.ascontiguousarray(frames.translations)
        self._rots = np.ascontiguousarray(frames.rotations)

    # ------------------------------------------------------------------ queries
    @property
    def n_nodes(self) -> int:
        """Number of nodes ``N``."""
        return int(self.node_frame.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of edges ``E``."""
        return int(self.edge_src.shape[0])

    def out_edges(self, node: int) -> np.ndarray:
        """Ids of the edges leaving ``node`` (continuation first, then transitions by ``D``)."""
        return self.out_order[self.out_ptr[node]:self.out_ptr[node + 1]]

    def continuation_of(self, node: int) -> int:
        """The continuation edge leaving ``node``, or ``-1`` (last node of its take)."""
        return int(self.continuation[node])

    def edge_clip(self, e: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw clip of edge ``e`` in the source take's coordinates.

        A continuation's clip is a read-only view of the frame store; a transition's blend is
        computed on each call (the graph keeps no cache, so it is never changed by being
        played; a :class:`kinesics.runtime.RuntimeModel` holds every blend precomputed).

        Returns
        -------
        translations : ndarray, shape (edge_frames[e], J, 3)
        rotations : ndarray, shape (edge_frames[e], J, 4)
        """
        e = int(e)
        if self.edge_kind[e] == CONTINUATION:
            f0 = self.node_frame[self.edge_src[e]]
            f1 = self.node_frame[self.edge_dst[e]]
            t, r = self._trans[f0:f1], self._rots[f0:f1]
            t.flags.writeable = False
            r.flags.writeable = False
            return t, r
        return blend_clip(self._trans, self._rots, int(self.node_frame[self.edge_src[e]]),
                          int(self.node_frame[self.edge_dst[e]]), self.blend_frames,
                          float(self.edge_yaw[e]), self.edge_shift[e])

    def edge_motion(self, e: int) -> Motion:
        """The frames edge ``e`` plays, as a Motion in the source take's coordinates."""
        t, r = self.edge_clip(e)
        return Motion(self.skeleton, t, r, self.fps)

    def transition_blends(self, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The blend clips of the transition edges ``edges`` (n,), vectorised:
        ``(n, blend_frames, J, 3)`` translations and ``(..., 4)`` rotations."""
        es = np.asarray(edges, dtype=np.int64)
        return blend_clips(self._trans, self._rots, self.node_frame[self.edge_src[es]],
                           self.node_frame[self.edge_dst[es]], self.blend_frames,
                           self.edge_yaw[es], self.edge_shift[es])

    def __repr__(self) -> str:
        n_t = int(np.sum(self.edge_kind == TRANSITION))
        return (f"MotionGraph({self.frames.n_frames} frames, {len(self.take_names)} takes, "
                f"{self.n_nodes} nodes, {self.n_edges - n_t} continuation + {n_t} transition "
                "edges)")

    # ------------------------------------------------------------------ file format
    def save(self, path: str | os.PathLike) -> None:
        """Write the graph to one versioned file (npz + JSON header, no pickle), atomically."""
        meta, arrays = self.to_arrays()
        save_archive(path, FILE_KIND, FILE_VERSION, meta, arrays)

    def to_arrays(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The graph as JSON metadata and plain arrays (what :meth:`save` writes; a model file
        embeds the same)."""
        sk = self.skeleton
        arrays = {
            "sk_names": np.array(sk.names, dtype=str),
            "sk_parents": sk.parents,
            "sk_offsets": sk.offsets,
            "sk_channels": np.array([" ".join(c) for c in sk.channels], dtype=str),
            "sk_end_parents": sk.end_site_parents,
            "sk_end_offsets": sk.end_site_offsets,
            "sk_position_absolute": np.array(sk.position_absolute, dtype=bool),
            "take_names": np.array(self.take_names, dtype=str),
            "take_offsets": self.take_offsets,
            "frames_translations": self.frames.translations,
            "frames_rotations": self.frames.rotations,
            "node_frame": self.node_frame,
            "edge_src": self.edge_src,
            "edge_dst": self.edge_dst,
            "edge_kind": self.edge_kind,
            "edge_distance": self.edge_distance,
            "edge_yaw": self.edge_yaw,
            "edge_shift": self.edge_shift,
        }
        from kinesics import __version__

        meta = {"fps": self.fps, "blend_frames": self.blend_frames, "stats": self.stats,
                "config": self.config, "software_version": __version__}
        return meta, arrays

    @classmethod
    def load(cls, path: str | os.PathLike) -> MotionGraph:
        """Read a graph written by :meth:`save`.

        Raises
        ------
        ModelFileError
            Missing, truncated, damaged, foreign or unknown-version file.
        """
        meta, z, _ = load_archive(path, FILE_KIND, (FILE_VERSION,))
        return cls.from_arrays(meta, z, path)

    @classmethod
    def from_arrays(cls, meta: dict, z: dict[str, np.ndarray],
                    path: str | os.PathLike = "<arrays>", prefix: str = "",
                    checked: dict[str, Any] | None = None) -> MotionGraph:
        """Rebuild a graph from :meth:`to_arrays` output, checking every field first
        (:func:`check_graph_arrays`; ``checked``: what that check already returned for these
        arrays, when the caller ran it, so that a file is checked once).

        Raises
        ------
        ModelFileError
            A missing, mistyped, out-of-range or inconsistent field; the message names
            ``path`` and the field (``prefix`` + its name).
        """
        v = checked if checked is not None else check_graph_arrays(meta, z, path, prefix)
        try:
            sk = Skeleton(names=v["names"], parents=v["parents"], offsets=v["offsets"],
                          channels=v["channels"], end_site_parents=v["end_parents"],
                          end_site_offsets=v["end_offsets"],
                          position_absolute=v["position_absolute"])
            frames = Motion(sk, v["translations"], v["rotations"], v["fps"])
        except KinesicsError as exc:  # pragma: no cover - every case is checked above
            raise ModelFileError(f"{path}: damaged graph ({exc})") from None
        return cls(frames=frames, take_names=v["take_names"], take_offsets=v["take_offsets"],
                   node_frame=v["node_frame"], edge_src=v["edge_src"], edge_dst=v["edge_dst"],
                   edge_kind=v["edge_kind"], edge_distance=v["edge_distance"],
                   edge_yaw=v["edge_yaw"], edge_shift=v["edge_shift"],
                   blend_frames=v["blend_frames"], stats=v["stats"], config=v["config"])


def reachable(n_nodes: int, src: np.ndarray, dst: np.ndarray, start: int = 0) -> np.ndarray:
    """Bool mask ``(n_nodes,)`` of the nodes a walk from ``start`` reaches along the edges
    ``src -> dst`` (breadth first, one numpy step per level; no graph library to import)."""
    order = np.argsort(src, kind="stable")
    ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n_nodes), out=ptr[1:])
    succ = np.asarray(dst)[order]
    seen = np.zeros(n_nodes, dtype=bool)
    seen[start] = True
    frontier = np.array([start], dtype=np.int64)
    while frontier.size:
        lo, hi = ptr[frontier], ptr[frontier + 1]
        counts = hi - lo
        if not counts.sum():
            break
        idx = np.repeat(lo - np.concatenate(([0], np.cumsum(counts)[:-1])), counts) \
            + np.arange(int(counts.sum()))
        nxt = succ[idx]
        nxt = nxt[~seen[nxt]]
        seen[nxt] = True  # repeats marked once; not np.unique, which imports numpy.ma (16 ms)
        frontier = np.sort(nxt)
        if frontier.size > 1:
            frontier = frontier[np.concatenate(([True], frontier[1:] != frontier[:-1]))]
    return seen


#: Largest magnitude of a length (offsets, translations) in a graph file, as in BVH.
_MAX_LENGTH = 1e9
#: Frame rates and blend lengths a graph file may hold.
_FPS_RANGE = (1e-3, 1e5)
_MAX_BLEND_FRAMES = 100_000


def check_graph_arrays(meta: Any, z: dict[str, np.ndarray], path: str | os.PathLike,
                       prefix: str = "") -> dict[str, Any]:
    """Check every field of a saved graph: types, shapes, dtypes, ranges, finiteness and the
    cross-references between them; return the fields ready to use.

    Checked: the skeleton (unique names, parents before children, valid channel lists, finite
    offsets), the frame store (finite translations, unit quaternions, take offsets that cut it
    into non-empty takes), the nodes (increasing frames inside the store), the edges (existing
    nodes, known kinds, finite non-negative distances, finite alignments; a continuation stays
    in its take and moves forward; a transition's blend lies inside its takes), that every node
    can go on (no dead end) and that the graph is strongly connected, and the metadata (``fps``,
    ``blend_frames`` >= 2, ``stats`` an object, ``config`` valid :class:`GraphConfig` settings).

    Parameters
    ----------
    meta : dict
        The graph's JSON metadata.
    z : dict of str to ndarray
        The graph's arrays (without ``prefix``).
    path : path
        The file, named in messages.
    prefix : str
        Prefix of the fields in the file (``"graph."`` inside a model file).

    Raises
    ------
    ModelFileError
        ``PATH: damaged file: field FIELD: expected ..., found ...``.
    """
    from kinesics.fileio import ArchiveFields, settings_from_dict
    from kinesics.graph.config import GraphConfig
    from kinesics.motion.skeleton import VALID_CHANNELS

    f = ArchiveFields(path, z, prefix)
    if not isinstance(meta, dict):
        raise f.fail("(metadata)", "a JSON object", type(meta).__name__)
    fm = ArchiveFields(path, {}, prefix)
    fps = fm.meta_value(meta, "fps", float, lo=_FPS_RANGE[0], hi=_FPS_RANGE[1])
    k = fm.meta_value(meta, "blend_frames", int, lo=2, hi=_MAX_BLEND_FRAMES)
    stats = fm.meta_value(meta, "stats", dict, optional=True, default={})
    version = meta.get("software_version")
    config = meta.get("config")
    if config is not None:
        settings_from_dict(GraphConfig, config, f"{path}: field {prefix}config", ModelFileError,
                           version if isinstance(version, str) else None)
    names = f.array("sk_names", "str", (None,), what="joint names")
    J = names.shape[0]
    if J == 0:
        raise f.fail("sk_names", "at least one joint", "none")
    names_t = tuple(str(n) for n in names)
    if len(set(names_t)) != J or any(not n.strip() for n in names_t):
        raise f.fail("sk_names", "distinct, non-empty joint names", repr(names_t[:5]))
    parents = f.array("sk_parents", "int", (J,), what="parent indices")
    if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
        raise f.fail("sk_parents", "-1 for joint 0 and an earlier joint for every other",
                     repr(parents[:8].tolist()))
    offsets = f.array("sk_offsets", "float", (J, 3), lo=-_MAX_LENGTH, hi=_MAX_LENGTH,
                      what="joint offsets")
    chans = f.array("sk_channels", "str", (J,), what="channel lists")
    channels = tuple(tuple(str(c).split()) for c in chans)
    for j, ch in enumerate(channels):
        if len(ch) > 6 or len(set(ch)) != len(ch) or any(c not in VALID_CHANNELS for c in ch):
            raise f.fail(f"sk_channels[{j}]", f"up to 6 distinct names of {VALID_CHANNELS}",
                         repr(" ".join(ch)))
    end_parents = f.array("sk_end_parents", "int", (None,), lo=0, hi=J - 1,
                          what="End Site joints")
    end_offsets = f.array("sk_end_offsets", "float", (end_parents.shape[0], 3),
                          lo=-_MAX_LENGTH, hi=_MAX_LENGTH, what="End Site offsets")
    absolute = f.array("sk_position_absolute", "bool", (J,))
    take_names = f.array("take_names", "str", (None,), what="take names")
    T = take_names.shape[0]
    if T == 0:
        raise f.fail("take_names", "at least one take", "none")
    trans = f.array("frames_translations", "float", (None, J, 3), lo=-_MAX_LENGTH,
                    hi=_MAX_LENGTH, what="joint translations")
    F = trans.shape[0]
    rots = f.array("frames_rotations", "float", (F, J, 4), what="joint rotations")
    if F == 0:
        raise f.fail("frames_translations", "at least one frame", "none")
    norm = np.einsum("fjk,fjk->fj", rots, rots)
    if not np.all(np.abs(norm - 1.0) <= 1e-6):
        raise f.fail("frames_rotations", "unit quaternions",
                     f"norms from {np.sqrt(norm.min()):.6g} to {np.sqrt(norm.max()):.6g}")
    offs = f.array("take_offsets", "int", (T + 1,), what="take boundaries")
    if offs[0] != 0 or offs[-1] != F or np.any(np.diff(offs) <= 0):
        raise f.fail("take_offsets", f"increasing frame indices from 0 to {F} (one take after "
                     "another, none empty)", repr(offs.tolist()[:8]))
    node_frame = f.array("node_frame", "int", (None,), lo=0, hi=F - 1, what="node frames")
    N = node_frame.shape[0]
    if N == 0:
        raise f.fail("node_frame", "at least one node", "none")
    if np.any(np.diff(node_frame) <= 0):
        raise f.fail("node_frame", "increasing frames", "frames out of order or repeated")
    src = f.array("edge_src", "int", (None,), lo=0, hi=N - 1, what="edge sources (nodes)")
    E = src.shape[0]
    dst = f.array("edge_dst", "int", (E,), lo=0, hi=N - 1, what="edge destinations (nodes)")
    kind = f.array("edge_kind", "int", (E,), lo=CONTINUATION, hi=TRANSITION, what="edge kinds")
    dist = f.array("edge_distance", "float", (E,), lo=0.0, what="frame distances")
    yaw = f.array("edge_yaw", "float", (E,), lo=-1e3, hi=1e3, what="heading changes (rad)")
    shift = f.array("edge_shift", "float", (E, 2), lo=-_MAX_LENGTH, hi=_MAX_LENGTH,
                    what="floor shifts")
    node_take = np.searchsorted(offs, node_frame, side="right") - 1
    cont = kind == CONTINUATION
    bad = cont & ((node_take[src] != node_take[dst]) | (node_frame[dst] <= node_frame[src]))
    if np.any(bad):
        e = int(np.argmax(bad))
        raise f.fail("edge_dst", "continuation edges that go forward inside their take",
                     f"edge {e} from frame {node_frame[src[e]]} to frame {node_frame[dst[e]]}")
    if np.any(np.bincount(src[cont], minlength=N) > 1):
        raise f.fail("edge_kind", "at most one continuation edge per node", "more")
    tr = ~cont
    s_end = offs[node_take[src] + 1]
    d_start = offs[node_take[dst]]
    bad = tr & ((node_frame[src] + k > s_end) | (node_frame[dst] - k < d_start))
    if np.any(bad):
        e = int(np.argmax(bad))
        raise f.fail("edge_src", f"transitions whose {k}-frame blend lies inside their takes",
                     f"edge {e} from frame {node_frame[src[e]]} to frame {node_frame[dst[e]]}")
    n_out = np.bincount(src, minlength=N)
    if np.any(n_out == 0):
        raise f.fail("edge_src", "an edge leaving every node (a walk must never get stuck)",
                     f"node {int(np.argmin(n_out))} without one")
    fwd, back = reachable(N, src, dst), reachable(N, dst, src)
    if not (fwd.all() and back.all()):
        n = int(np.count_nonzero(fwd & back))
        raise f.fail("edge_dst", "a strongly connected graph",
                     f"{N - n} of {N} nodes not on a cycle through node 0")
    return {"fps": fps, "blend_frames": int(k), "stats": stats, "config": config,
            "names": names_t, "parents": parents, "offsets": offsets, "channels": channels,
            "end_parents": end_parents, "end_offsets": end_offsets,
            "position_absolute": tuple(bool(x) for x in absolute),
            "take_names": tuple(str(n) for n in take_names), "take_offsets": offs,
            "translations": trans, "rotations": rots, "node_frame": node_frame,
            "edge_src": src, "edge_dst": dst, "edge_kind": kind, "edge_distance": dist,
            "edge_yaw": yaw, "edge_shift": shift}
