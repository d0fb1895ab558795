"""Motion graphs (Kovar & Gleicher 2002) with the frame distance of Lee et al. (2002).

Build one from takes with :func:`build_graph`, walk it with :class:`Player` or
:func:`random_walk`, save and load it with :meth:`MotionGraph.save` / :meth:`MotionGraph.load`.
"""

from kinesics._lazy import lazy_exports

#: Public name -> the module it lives in (imported on first use).
_EXPORTS = {
    "build_graph": "kinesics.graph.build",
    "GraphConfig": "kinesics.graph.config",
    "Minima": "kinesics.graph.distance",
    "distance_block": "kinesics.graph.distance",
    "minima_block": "kinesics.graph.distance",
    "nearest_neighbours": "kinesics.graph.distance",
    "FrameFeatures": "kinesics.graph.features",
    "compute_features": "kinesics.graph.features",
    "default_joint_weights": "kinesics.graph.features",
    "exact_distance": "kinesics.graph.features",
    "CONTINUATION": "kinesics.graph.graph",
    "TRANSITION": "kinesics.graph.graph",
    "MotionGraph": "kinesics.graph.graph",
    "Player": "kinesics.graph.walk",
    "iter_walk": "kinesics.graph.walk",
    "random_walk": "kinesics.graph.walk",
    "random_walk_edges": "kinesics.graph.walk",
}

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
