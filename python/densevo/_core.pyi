"""densevo core: SE(3), cameras, RGB-D frames and robust direct alignment"""

from collections.abc import Sequence
from typing import Annotated

import numpy
from numpy.typing import NDArray


def se3_exp(xi: object) -> Annotated[NDArray[numpy.float64], dict(shape=(4, 4), order='F')]:
    """
    Exponential map of SE(3): twist xi = [v; w] (translation first) -> 4x4 transform.
    """

def se3_log(T: object) -> Annotated[NDArray[numpy.float64], dict(shape=(6), order='C')]:
    """
    Logarithm of SE(3): 4x4 rigid transform -> twist [v; w]; rotation angle in [0, pi].
    """

def se3_adjoint(T: object) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
    """
    Adjoint of SE(3) in [v; w] order: [[R, hat(t) R], [0, R]], so T exp(x) T^-1 = exp(Adj(T) x).
    """

def se3_left_jacobian(xi: object) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
    """Left Jacobian of SE(3): exp(xi + d) ~ exp(J_l d) exp(xi)."""

def se3_right_jacobian(xi: object) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
    """Right Jacobian of SE(3): exp(xi + d) ~ exp(xi) exp(J_r d)."""

def so3_exp(omega: object) -> Annotated[NDArray[numpy.float64], dict(shape=(3, 3), order='F')]:
    """Exponential map of SO(3): rotation vector -> 3x3 rotation matrix."""

def so3_log(R: object) -> Annotated[NDArray[numpy.float64], dict(shape=(3), order='C')]:
    """
    Logarithm of SO(3): 3x3 rotation matrix -> rotation vector (angle in [0, pi]).
    """

class PinholeCamera:
    """
    Pinhole intrinsics with optional Brown-Conrady distortion (k1, k2, p1, p2, k3). Integer pixel coordinates are pixel centres.
    """

    def __init__(self, fx: float, fy: float, cx: float, cy: float, width: int, height: int, distortion: object | None = None) -> None: ...

    @property
    def fx(self) -> float: ...

    @property
    def fy(self) -> float: ...

    @property
    def cx(self) -> float: ...

    @property
    def cy(self) -> float: ...

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    @property
    def K(self) -> Annotated[NDArray[numpy.float64], dict(shape=(3, 3), order='F')]: ...

    @property
    def distortion(self) -> list[float] | None: ...

    def at_level(self, level: int) -> PinholeCamera:
        """
        Intrinsics of pyramid level `level` of the undistorted images: f/2^l, (c+0.5)/2^l-0.5.
        """

    def undistorted(self) -> PinholeCamera: ...

    def project(self, p: object) -> Annotated[NDArray[numpy.float64], dict(shape=(2), order='C')] | None:
        """
        Pixel of a camera-frame point (None when z <= 0); distortion is not applied.
        """

    def __repr__(self) -> str: ...

class RgbdFrame:
    """
    An RGB-D frame, undistorted once; its pyramid, gradients and reference points are built on first use and kept; `threads` prepare it (results do not depend on it). With `finest_level` >= 1 (the alignment's), level 1 is made straight from the input images (resampled through the undistortion with lens distortion, 2x2 means without) and level 0 is never built.
    """

    def __init__(self, image: object, depth: object, camera: PinholeCamera, depth_scale: float = 5000.0, min_depth: float = 0.10000000149011612, max_depth: float = 10.0, smooth: bool = False, threads: int = 1, finest_level: int = 0) -> None: ...

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    @property
    def camera(self) -> PinholeCamera: ...

    @property
    def valid_depth_ratio(self) -> float: ...

    @property
    def max_levels(self) -> int: ...

    def intensity(self, level: int = 0) -> NDArray[numpy.float32]:
        """Undistorted intensity in [0, 1] of a pyramid level (a copy)."""

    def depth(self, level: int = 0) -> NDArray[numpy.float32]:
        """
        Undistorted depth in metres of a pyramid level, NaN where missing (a copy).
        """

class AlignOptions:
    """Every option of densevo.align; validated on construction."""

    def __init__(self, **kwargs) -> None: ...

    @property
    def levels(self) -> int: ...

    @levels.setter
    def levels(self, arg: int, /) -> None: ...

    @property
    def finest_level(self) -> int: ...

    @finest_level.setter
    def finest_level(self, arg: int, /) -> None: ...

    @property
    def threads(self) -> int: ...

    @threads.setter
    def threads(self, arg: int, /) -> None: ...

    @property
    def solver(self) -> str: ...

    @solver.setter
    def solver(self, arg: str, /) -> None: ...

    @property
    def max_iterations(self) -> int: ...

    @max_iterations.setter
    def max_iterations(self, arg: int, /) -> None: ...

    @property
    def max_iterations_per_level(self) -> list[int]: ...

    @max_iterations_per_level.setter
    def max_iterations_per_level(self, arg: Sequence[int], /) -> None: ...

    @property
    def step_tolerance(self) -> float: ...

    @step_tolerance.setter
    def step_tolerance(self, arg: float, /) -> None: ...

    @property
    def step_pixel_tolerance(self) -> float: ...

    @step_pixel_tolerance.setter
    def step_pixel_tolerance(self, arg: float, /) -> None: ...

    @property
    def cost_tolerance(self) -> float: ...

    @cost_tolerance.setter
    def cost_tolerance(self, arg: float, /) -> None: ...

    @property
    def lm_initial_lambda(self) -> float: ...

    @lm_initial_lambda.setter
    def lm_initial_lambda(self, arg: float, /) -> None: ...

    @property
    def lm_lambda_up(self) -> float: ...

    @lm_lambda_up.setter
    def lm_lambda_up(self, arg: float, /) -> None: ...

    @property
    def lm_lambda_down(self) -> float: ...

    @lm_lambda_down.setter
    def lm_lambda_down(self, arg: float, /) -> None: ...

    @property
    def lm_max_lambda(self) -> float: ...

    @lm_max_lambda.setter
    def lm_max_lambda(self, arg: float, /) -> None: ...

    @property
    def weight(self) -> str:
        """
        Weight function of the photometric term: l2, huber, laplace, cauchy, tukey, student_t. Setting it resets weight_param to that function's default.
        """

    @weight.setter
    def weight(self, arg: str, /) -> None: ...

    @property
    def weight_param(self) -> float:
        """Huber k, Cauchy c, Tukey c, Student-t nu, Laplace eps."""

    @weight_param.setter
    def weight_param(self, arg: float, /) -> None: ...

    @property
    def scale_estimator(self) -> str:
        """
        Scale of the photometric residuals: student_t (iterative, Kerl et al. 2013), mad, fixed.
        """

    @scale_estimator.setter
    def scale_estimator(self, arg: str, /) -> None: ...

    @property
    def fixed_sigma(self) -> float: ...

    @fixed_sigma.setter
    def fixed_sigma(self, arg: float, /) -> None: ...

    @property
    def min_gradient(self) -> float: ...

    @min_gradient.setter
    def min_gradient(self, arg: float, /) -> None: ...

    @property
    def geometric_weight(self) -> float: ...

    @geometric_weight.setter
    def geometric_weight(self, arg: float, /) -> None: ...

    @property
    def depth_weight(self) -> str: ...

    @depth_weight.setter
    def depth_weight(self, arg: str, /) -> None: ...

    @property
    def depth_weight_param(self) -> float: ...

    @depth_weight_param.setter
    def depth_weight_param(self, arg: float, /) -> None: ...

    @property
    def depth_scale_estimator(self) -> str: ...

    @depth_scale_estimator.setter
    def depth_scale_estimator(self, arg: str, /) -> None: ...

    @property
    def prior_information(self) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
        """
        Information (inverse covariance) of the Gaussian motion prior, 6x6 or its diagonal, in [v; w] order (1/m^2, 1/rad^2); zero = no prior.
        """

    @prior_information.setter
    def prior_information(self, arg: object, /) -> None: ...

    @property
    def min_residuals(self) -> int: ...

    @min_residuals.setter
    def min_residuals(self, arg: int, /) -> None: ...

    @property
    def min_valid_ratio(self) -> float: ...

    @min_valid_ratio.setter
    def min_valid_ratio(self, arg: float, /) -> None: ...

    @property
    def inlier_threshold(self) -> float: ...

    @inlier_threshold.setter
    def inlier_threshold(self, arg: float, /) -> None: ...

    @property
    def min_inlier_ratio(self) -> float: ...

    @min_inlier_ratio.setter
    def min_inlier_ratio(self, arg: float, /) -> None: ...

    @property
    def max_translation(self) -> float: ...

    @max_translation.setter
    def max_translation(self, arg: float, /) -> None: ...

    @property
    def max_rotation(self) -> float: ...

    @max_rotation.setter
    def max_rotation(self, arg: float, /) -> None: ...

    @property
    def degenerate_threshold(self) -> float: ...

    @degenerate_threshold.setter
    def degenerate_threshold(self, arg: float, /) -> None: ...

    @property
    def covariance_window(self) -> int: ...

    @covariance_window.setter
    def covariance_window(self, arg: int, /) -> None: ...

    def validate(self) -> None: ...

    def __copy__(self) -> AlignOptions: ...

    def __deepcopy__(self, memo: object) -> AlignOptions: ...

    def __repr__(self) -> str: ...

class LevelStatistics:
    @property
    def level(self) -> int: ...

    @property
    def iterations(self) -> int: ...

    @property
    def points(self) -> int: ...

    @property
    def residuals(self) -> int: ...

    @property
    def depth_residuals(self) -> int: ...

    @property
    def initial_cost(self) -> float: ...

    @property
    def final_cost(self) -> float: ...

    @property
    def sigma(self) -> float: ...

    @property
    def depth_sigma(self) -> float: ...

    @property
    def skipped(self) -> bool: ...

    @property
    def costs(self) -> list[float]:
        """Cost at each iteration before its step (scale held fixed)."""

    @property
    def step_norms(self) -> list[float]:
        """Norm of each step tried."""

    def __repr__(self) -> str: ...

class AlignResult:
    @property
    def T_cur_ref(self) -> Annotated[NDArray[numpy.float64], dict(shape=(4, 4), order='F')]:
        """
        4x4 transform mapping points of the reference camera into the current camera.
        """

    @property
    def covariance(self) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
        """
        6x6 covariance of delta in T_true = T_cur_ref @ exp(delta), [v; w] order.
        """

    @property
    def covariance_left(self) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]:
        """
        6x6 covariance of delta in T_true = exp(delta) @ T_cur_ref (Adj(T) cov Adj(T)^T).
        """

    @property
    def information(self) -> Annotated[NDArray[numpy.float64], dict(shape=(6, 6), order='F')]: ...

    @property
    def ok(self) -> bool:
        """True only for a usable estimate (converged or out of iterations)."""

    @property
    def status(self) -> str: ...

    @property
    def iterations(self) -> int: ...

    @property
    def cost(self) -> float: ...

    @property
    def valid_ratio(self) -> float: ...

    @property
    def inlier_ratio(self) -> float:
        """Share of residuals with |r| < inlier_threshold."""

    @property
    def inflation(self) -> float: ...

    @property
    def levels(self) -> list[LevelStatistics]: ...

    def __repr__(self) -> str: ...

def align(reference: RgbdFrame, current: RgbdFrame, options: AlignOptions | None = None, initial: object | None = None, prior_mean: object | None = None) -> AlignResult:
    """
    Estimates T_cur_ref (reference camera -> current camera) by robust coarse-to-fine direct alignment. `initial` is the starting estimate and, unless `prior_mean` is given, the mean of the motion prior.
    """
