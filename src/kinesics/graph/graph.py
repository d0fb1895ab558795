"""The MotionGraph: frame store, nodes, edges, edge clips, and its file format."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError, ModelFileError
from kinesics.fileio import load_archive, require, save_archive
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

    def blends(self, chunk: int = 512) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every transition's blend clip, computed now (vectorised over transitions in chunks).

        Costs ``transitions x blend_frames`` frames of memory (about 140 MB for the 60k-frame
        ReActIdle graph).

        Returns
        -------
        index : ndarray of int64, shape (E,)
            Row of each edge's blend in the arrays below; -1 for continuation edges.
        translations : ndarray, shape (n_transitions, blend_frames, J, 3)
        rotations : ndarray, shape (n_transitions, blend_frames, J, 4)
        """
        tr = np.flatnonzero(self.edge_kind == TRANSITION)
        index = np.full(self.n_edges, -1, dtype=np.int64)
        index[tr] = np.arange(tr.shape[0])
        J, k = self.skeleton.n_joints, self.blend_frames
        t_all = np.empty((tr.shape[0], k, J, 3))
        r_all = np.empty((tr.shape[0], k, J, 4))
        for a in range(0, tr.shape[0], chunk):
            es = tr[a:a + chunk]
            t_all[a:a + len(es)], r_all[a:a + len(es)] = blend_clips(
                self._trans, self._rots, self.node_frame[self.edge_src[es]],
                self.node_frame[self.edge_dst[es]], k, self.edge_yaw[es], self.edge_shift[es])
        return index, t_all, r_all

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
        meta = {"fps": self.fps, "blend_frames": self.blend_frames, "stats": self.stats,
                "config": self.config}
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
                    path: str | os.PathLike = "<arrays>") -> MotionGraph:
        """Rebuild a graph from :meth:`to_arrays` output, checking its consistency.

        Raises
        ------
        ModelFileError
            Missing or inconsistent arrays (``path`` names the file in the message).
        """
        names = ["sk_names", "sk_parents", "sk_offsets", "sk_channels", "sk_end_parents",
                 "sk_end_offsets", "sk_position_absolute", "take_names", "take_offsets",
                 "frames_translations", "frames_rotations", "node_frame", "edge_src",
                 "edge_dst", "edge_kind", "edge_distance", "edge_yaw", "edge_shift"]
        require(z, path, names)
        try:
            sk = Skeleton(
                names=tuple(str(n) for n in z["sk_names"]),
                parents=z["sk_parents"], offsets=z["sk_offsets"],
                channels=tuple(tuple(str(c).split()) for c in z["sk_channels"]),
                end_site_parents=z["sk_end_parents"], end_site_offsets=z["sk_end_offsets"],
                position_absolute=tuple(bool(x) for x in z["sk_position_absolute"]),
            )
            frames = Motion(sk, z["frames_translations"], z["frames_rotations"],
                            float(meta["fps"]))
            F = frames.n_frames
            N = z["node_frame"].shape[0]
            offs = z["take_offsets"]
            E = z["edge_src"].shape[0]
            problems = []
            if offs.ndim != 1 or offs.shape[0] != len(z["take_names"]) + 1 or offs[0] != 0 \
                    or offs[-1] != F or np.any(np.diff(offs) < 0):
                problems.append("take offsets do not match the frames")
            if N and (np.any(z["node_frame"] < 0) or np.any(z["node_frame"] >= F)
                      or np.any(np.diff(z["node_frame"]) <= 0)):
                problems.append("node frames out of range")
            for n in ("edge_dst", "edge_kind", "edge_distance", "edge_yaw"):
                if z[n].shape != (E,):
                    problems.append(f"{n} has the wrong shape")
            if z["edge_shift"].shape != (E, 2):
                problems.append("edge_shift has the wrong shape")
            if E and (np.any(z["edge_src"] < 0) or np.any(z["edge_src"] >= N)
                      or np.any(z["edge_dst"] < 0) or np.any(z["edge_dst"] >= N)):
                problems.append("edges point to missing nodes")
            if E and not np.all(np.isin(z["edge_kind"], (CONTINUATION, TRANSITION))):
                problems.append("unknown edge kinds")
            bf = int(meta["blend_frames"])
            if problems:
                raise ModelFileError(f"{path}: damaged graph file: {'; '.join(problems)}")
            return cls(frames=frames, take_names=tuple(str(n) for n in z["take_names"]),
                       take_offsets=offs, node_frame=z["node_frame"], edge_src=z["edge_src"],
                       edge_dst=z["edge_dst"], edge_kind=z["edge_kind"],
                       edge_distance=z["edge_distance"], edge_yaw=z["edge_yaw"],
                       edge_shift=z["edge_shift"], blend_frames=bf,
                       stats=meta.get("stats"), config=meta.get("config"))
        except ModelFileError:
            raise
        except (KeyError, TypeError, ValueError, IndexError, KinesicsError) as exc:
            # inconsistent arrays or fields in a file that passed the header check
            raise ModelFileError(f"{path}: damaged graph file ({exc})") from None
