"""densevo: dense direct RGB-D visual odometry.

Robust coarse-to-fine photometric (and optionally geometric) alignment of RGB-D frames on
SE(3), after Kerl, Sturm and Cremers, "Robust Odometry Estimation for RGB-D Cameras",
ICRA 2013, with pose covariances, a motion prior, an odometry pipeline for TUM RGB-D
sequences and its evaluation.

Conventions (docs/conventions.md): ``T_a_b`` maps points of frame b into frame a; twists are
``[v; w]`` (translation first); increments compose on the right, ``T <- T @ exp(delta)``.
"""

from ._core import (
    AlignOptions,
    AlignResult,
    LevelStatistics,
    PinholeCamera,
    RgbdFrame,
    align,
    buffer_cache_limits,
    build_info,
    cached_buffer_bytes,
    se3_adjoint,
    se3_exp,
    se3_left_jacobian,
    se3_log,
    se3_right_jacobian,
    set_buffer_cache_limits,
    set_kernels,
    set_thread_pool_spin_us,
    so3_exp,
    so3_log,
    thread_pool_spin_us,
)
from .errors import DensevoError, InputError
from .odometry import FrameResult, Odometry
from .options import OdometryOptions
from .runner import SequenceRun, run_sequence
from .slam import Slam, SlamOptions  # the solver (gtsam, extra 'slam') is imported on use

__version__ = "0.1.0"

__all__ = [
    "AlignOptions",
    "AlignResult",
    "DensevoError",
    "FrameResult",
    "InputError",
    "LevelStatistics",
    "Odometry",
    "OdometryOptions",
    "PinholeCamera",
    "RgbdFrame",
    "SequenceRun",
    "Slam",
    "SlamOptions",
    "align",
    "buffer_cache_limits",
    "build_info",
    "cached_buffer_bytes",
    "run_sequence",
    "se3_adjoint",
    "se3_exp",
    "se3_left_jacobian",
    "se3_log",
    "se3_right_jacobian",
    "set_buffer_cache_limits",
    "set_kernels",
    "set_thread_pool_spin_us",
    "so3_exp",
    "so3_log",
    "thread_pool_spin_us",
]
