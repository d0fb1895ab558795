"""Motion graphs (Kovar & Gleicher 2002) with the frame distance of Lee et al. (2002).

Build one from takes with :func:`build_graph`, walk it with :class:`Player` or
:func:`random_walk`, save and load it with :meth:`MotionGraph.save` / :meth:`MotionGraph.load`.
"""

from kinesics.graph.build import build_graph
from kinesics.graph.config import GraphConfig
from kinesics.graph.distance import Minima, distance_block, minima_block, nearest_neighbours
from kinesics.graph.features import (
    FrameFeatures,
    compute_features,
    default_joint_weights,
    exact_distance,
)
from kinesics.graph.graph import CONTINUATION, TRANSITION, MotionGraph
from kinesics.graph.walk import Player, iter_walk, random_walk, random_walk_edges

__all__ = [
    "CONTINUATION",
    "TRANSITION",
    "FrameFeatures",
    "GraphConfig",
    "Minima",
    "MotionGraph",
    "Player",
    "build_graph",
    "compute_features",
    "default_joint_weights",
    "distance_block",
    "exact_distance",
    "iter_walk",
    "minima_block",
    "nearest_neighbours",
    "random_walk",
    "random_walk_edges",
]
