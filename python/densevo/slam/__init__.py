"""Dense visual SLAM: keyframe pose graph, loop closures, pose-graph optimisation.

- :mod:`densevo.slam.system`: :class:`Slam` and :class:`SlamOptions`.
- :mod:`densevo.slam.graph`: :class:`PoseGraph`, :class:`Keyframe`, :class:`Edge`.
- :mod:`densevo.slam.loops`: loop-closure search and verification.
- :mod:`densevo.slam.optimizer`: the GTSAM back end (the optional extra ``slam``).
- :mod:`densevo.slam.g2o`: the graph in g2o's text format.
- :mod:`densevo.slam.runner`: running SLAM over a TUM sequence.
"""

from .g2o import format_g2o, read_g2o, write_g2o
from .graph import Edge, Keyframe, PoseGraph
from .optimizer import SlamUnavailable, gtsam_available
from .system import BackendStats, Slam, SlamOptions

__all__ = [
    "BackendStats",
    "Edge",
    "Keyframe",
    "PoseGraph",
    "Slam",
    "SlamOptions",
    "SlamUnavailable",
    "format_g2o",
    "gtsam_available",
    "read_g2o",
    "write_g2o",
]
