"""Smooth camera trajectories with known velocities, and small SE(3) helpers.

A trajectory is ``T_world_cam(t)``: the position is a sum of sinusoids per axis
inside a box in the middle of the room, and the orientation is built from yaw
(about world z), pitch and roll angles that are sums of sinusoids too. Both are
smooth (C-infinity) and their derivatives are analytic, so linear and angular
velocities are exact; a single time scale per part sets the mean speeds
("slow": 0.25 m/s and 12.5 deg/s, "fast": 1 m/s and 40 deg/s, averaged over the
reference duration of 10 s).

SE(3) conventions (docs/conventions.md): twists are ``[v; w]``, translation
first, and ``exp`` is the closed form of the lecture notes,
``exp([v; w]) = [[R, V v], [0, 1]]`` with ``R = exp(hat(w))`` (Rodrigues) and
``V = I + (1 - cos t) / t^2 hat(w) + (t - sin t) / t^3 hat(w)^2``, ``t = |w|``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from densevo.errors import InputError

#: Frame rate of generated sequences (Hz).
FRAME_RATE = 30.0
#: Duration over which trajectory speeds are calibrated (seconds; 300 frames).
REFERENCE_DURATION = 10.0

# Camera-frame axes (x right, y down, z forward) expressed in the world (z up)
# for a camera looking along +x: the columns are cam x = -y_w, cam y = -z_w, cam z = +x_w.
_R_WORLD_CAM0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

MOTION_PROFILES = {
    # name: (mean linear speed m/s, mean angular speed rad/s)
    "slow": (0.25, np.deg2rad(12.5)),
    "fast": (1.0, np.deg2rad(40.0)),
}


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix with ``hat(w) @ x == cross(w, x)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues' formula)."""
    w = np.asarray(w, dtype=np.float64)
    th = float(np.linalg.norm(w))
    W = hat(w)
    if th < 1e-4:  # Taylor series of sin(t)/t and (1 - cos t)/t^2
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = np.sin(th) / th, 2.0 * np.sin(0.5 * th) ** 2 / (th * th)
    return np.eye(3) + a * W + b * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (angle in [0, pi])."""
    R = np.asarray(R, dtype=np.float64)
    cos_th = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    th = float(np.arccos(cos_th))
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-4:
        return 0.5 * v * (1.0 + th * th / 6.0)
    if np.pi - th < 1e-3:  # near pi: axis from the symmetric part
        S = 0.5 * (R + R.T) - np.eye(3) * cos_th
        k = int(np.argmax(np.diag(S)))
        axis = S[k] / np.sqrt(max(S[k, k], 1e-300))
        if axis @ v < 0:
            axis = -axis
        return th * axis / np.linalg.norm(axis)
    return th / (2.0 * np.sin(th)) * v


def se3_exp(xi) -> np.ndarray:
    """4x4 transform of the twist ``xi = [v; w]`` (translation first)."""
    xi = np.asarray(xi, dtype=np.float64)
    if xi.shape != (6,) or not np.all(np.isfinite(xi)):
        raise InputError(f"twist must be a finite 6-vector [v; w], got shape {xi.shape}")
    v, w = xi[:3], xi[3:]
    th = float(np.linalg.norm(w))
    W = hat(w)
    if th < 1e-4:
        b, c = 0.5 - th * th / 24.0, 1.0 / 6.0 - th * th / 120.0
    else:
        b = 2.0 * np.sin(0.5 * th) ** 2 / (th * th)
        c = (th - np.sin(th)) / th**3
    T = np.eye(4)
    T[:3, :3] = so3_exp(w)
    T[:3, 3] = (np.eye(3) + b * W + c * (W @ W)) @ v
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(qx, qy, qz, qw)`` of a rotation matrix, with ``qw >= 0``.

    Shepperd's method: divide by the largest of the four squared components so
    the result is accurate for every rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    diag = np.array([R[0, 0], R[1, 1], R[2, 2], t])
    k = int(np.argmax(diag))
    if k == 3:
        s = 2.0 * np.sqrt(1.0 + t)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i, j, l = k, (k + 1) % 3, (k + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[l, l], 1e-300))
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[l] = (R[l, i] + R[i, l]) / s
        q[3] = (R[l, j] - R[j, l]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quaternion_to_rotation(q) -> np.ndarray:
    """Rotation matrix of a quaternion ``(qx, qy, qz, qw)`` (normalised first)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def look_pose(position, yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """``T_world_cam`` at ``position`` (world, z up) looking along heading ``yaw``.

    ``yaw`` is measured about world z from +x, ``pitch`` > 0 tilts the optical
    axis up, ``roll`` rotates about the optical axis:
    ``R = Rz(yaw) R0 Rx(pitch) Rz(roll)`` with ``R0`` the camera looking along +x.
    """
    T = np.eye(4)
    T[:3, :3] = _rot_z(yaw) @ _R_WORLD_CAM0 @ _rot_x(pitch) @ _rot_z(roll)
    T[:3, 3] = position
    return T


@dataclass(frozen=True)
class _SineSum:
    """``f(s) = c + sum_i a_i sin(w_i s + p_i)`` and its derivative."""

    c: float
    a: tuple
    w: tuple
    p: tuple

    def value(self, s):
        s = np.asarray(s, dtype=np.float64)
        return self.c + sum(a * np.sin(w * s + p) for a, w, p in zip(self.a, self.w, self.p))

    def deriv(self, s):
        s = np.asarray(s, dtype=np.float64)
        return sum(a * w * np.cos(w * s + p) for a, w, p in zip(self.a, self.w, self.p))

    def bound(self) -> tuple[float, float]:
        """Range guaranteed by the amplitudes."""
        r = float(sum(abs(a) for a in self.a))
        return self.c - r, self.c + r


#: Box (world frame) the default trajectories stay in: centre and half size.
#: It keeps >= 0.5 m from every surface of :meth:`Scene.default`.
CAMERA_BOX_CENTRE = (0.0, 0.0, 1.45)
CAMERA_BOX_HALF = (1.1, 0.8, 0.45)


class Trajectory:
    """Smooth ``T_world_cam(t)`` with analytic velocities.

    Position ``p(t) = P(alpha t)`` and angles ``(yaw, pitch, roll)(t) =
    Theta(beta t)`` with sine sums ``P``, ``Theta``; the time scales ``alpha``
    and ``beta`` are calibrated so the mean speeds over ``[0, REFERENCE_DURATION]``
    equal the requested ones.
    """

    def __init__(self, kind: str = "slow", seed: int = 0,
                 linear_speed: float | None = None, angular_speed: float | None = None):
        if kind not in MOTION_PROFILES:
            raise InputError(f"motion must be one of {sorted(MOTION_PROFILES)}, got {kind!r}")
        if int(seed) != seed or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        v_ref, w_ref = MOTION_PROFILES[kind]
        self.kind = kind
        self.seed = int(seed)
        self.target_linear_speed = float(v_ref if linear_speed is None else linear_speed)
        self.target_angular_speed = float(w_ref if angular_speed is None else angular_speed)
        if not (self.target_linear_speed > 0 and self.target_angular_speed > 0):
            raise InputError("linear_speed and angular_speed must be positive")
        rng = np.random.default_rng([self.seed, 77])

        def phases(n):
            return tuple(rng.uniform(0.0, 2.0 * np.pi, n))

        c, h = CAMERA_BOX_CENTRE, CAMERA_BOX_HALF
        # Two incommensurate components per axis; amplitudes sum to the half size.
        self._pos = (
            _SineSum(c[0], (0.70 * h[0], 0.30 * h[0]), (1.00, 2.31), phases(2)),
            _SineSum(c[1], (0.70 * h[1], 0.30 * h[1]), (1.37, 2.83), phases(2)),
            _SineSum(c[2], (0.65 * h[2], 0.35 * h[2]), (0.83, 1.91), phases(2)),
        )
        yaw0 = rng.uniform(-np.pi, np.pi)
        self._ang = (
            _SineSum(yaw0, (1.30, 0.45), (0.50, 1.27), phases(2)),       # yaw
            _SineSum(-0.30, (0.16, 0.07), (0.71, 1.63), phases(2)),      # pitch (look down a little)
            _SineSum(0.0, (0.07, 0.03), (0.93, 2.17), phases(2)),        # roll
        )
        self.alpha = self._calibrate(self._linear_speed_raw, self.target_linear_speed)
        self.beta = self._calibrate(self._angular_speed_raw, self.target_angular_speed)

    # -- calibration ------------------------------------------------------------

    def _linear_speed_raw(self, s):
        return np.sqrt(sum(f.deriv(s) ** 2 for f in self._pos))

    def _angular_speed_raw(self, s):
        return np.linalg.norm(self._omega_raw(s), axis=0)

    @staticmethod
    def _calibrate(speed_raw, target: float) -> float:
        """Smallest time scale k with mean_{t in [0, D]} k |f'(k t)| = target.

        g(k) = k mean |f'(k t)| is continuous with g(0) = 0 but not monotonic
        over a finite window, so the first sign change on a log grid is
        bracketed and refined by bisection.
        """
        t = np.linspace(0.0, REFERENCE_DURATION, 801)

        def g(k):
            return k * float(np.mean(speed_raw(k * t))) - target

        grid = np.geomspace(1e-2, 1e2, 80)
        values = np.array([g(k) for k in grid])
        above = np.flatnonzero(values >= 0.0)
        if above.size == 0 or above[0] == 0:
            raise InputError(f"cannot reach mean speed {target!r} with this trajectory shape")
        lo, hi = grid[above[0] - 1], grid[above[0]]
        for _ in range(36):  # bracket ratio 1.12 -> relative precision ~1e-12
            mid = 0.5 * (lo + hi)
            if g(mid) >= 0.0:
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)

    # -- evaluation ----------------------------------------------------------------

    def _omega_raw(self, s):
        """World angular velocity of R(s) = Rz(yaw) R0 Rx(pitch) Rz(roll) per unit s, shape (3, N).

        d/ds R R^T = yaw' hat(e_z) + pitch' hat(Rz R0 e_x) + roll' hat(Rz R0 Rx e_z), with
        Rz R0 e_x = (sin yaw, -cos yaw, 0) and Rz R0 Rx e_z = (cos yaw cos p, sin yaw cos p, sin p).
        """
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        yaw, pitch = self._ang[0].value(s), self._ang[1].value(s)
        dyaw, dpitch, droll = (f.deriv(s) for f in self._ang)
        cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
        return np.stack([
            dpitch * sy + droll * cy * cp,
            -dpitch * cy + droll * sy * cp,
            dyaw + droll * sp,
        ])

    def pose(self, t: float) -> np.ndarray:
        """``T_world_cam`` at time ``t`` (seconds)."""
        s_p, s_r = self.alpha * float(t), self.beta * float(t)
        position = [f.value(s_p) for f in self._pos]
        yaw, pitch, roll = (float(f.value(s_r)) for f in self._ang)
        return look_pose(position, yaw, pitch, roll)

    def poses(self, times) -> np.ndarray:
        """Stack of poses (N, 4, 4)."""
        return np.stack([self.pose(t) for t in np.asarray(times, dtype=np.float64).ravel()])

    def velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(v_world, omega_world)``: linear (m/s) and angular (rad/s) velocity in the world frame.

        ``d/dt R_world_cam = hat(omega_world) R_world_cam``.
        """
        v = np.array([self.alpha * float(f.deriv(self.alpha * t)) for f in self._pos])
        w = self.beta * self._omega_raw(self.beta * t)[:, 0]
        return v, w

    def twist_cam(self, t: float) -> np.ndarray:
        """Body-frame velocity ``[v; w]`` with ``d/dt T_world_cam = T_world_cam hat([v; w])``."""
        T = self.pose(t)
        v, w = self.velocity(t)
        R = T[:3, :3]
        return np.concatenate([R.T @ v, R.T @ w])

    def speed_stats(self, times) -> dict:
        """Mean / max linear (m/s) and angular (deg/s) speed at ``times``."""
        times = np.asarray(times, dtype=np.float64)
        lin = self.alpha * self._linear_speed_raw(self.alpha * times)
        ang = np.rad2deg(self.beta * self._angular_speed_raw(self.beta * times))
        return {"mean_linear_speed": float(np.mean(lin)), "max_linear_speed": float(np.max(lin)),
                "mean_angular_speed_deg": float(np.mean(ang)), "max_angular_speed_deg": float(np.max(ang))}

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box guaranteed to contain every position of the trajectory."""
        lo, hi = zip(*(f.bound() for f in self._pos))
        return np.array(lo), np.array(hi)


def frame_times(frames: int, rate: float = FRAME_RATE) -> np.ndarray:
    """Times ``k / rate`` for ``k = 0..frames-1``."""
    return np.arange(int(frames)) / float(rate)


def min_clearance(scene, trajectory: Trajectory, times, include_moving: bool = True) -> float:
    """Smallest distance from the camera centre to any scene surface over ``times``."""
    times = np.asarray(times, dtype=np.float64).ravel()
    positions = np.stack([trajectory.pose(t)[:3, 3] for t in times])
    if scene.moving_label is None or not include_moving:  # static surfaces: one batched query
        return float(np.min(scene.signed_distance(positions, include_moving=False)))
    return float(min(scene.signed_distance(p[None], time=t)[0] for p, t in zip(positions, times)))


class LoopTrajectory:
    """A closed camera path that returns to its start and sees the same views again.

    Over one period ``D`` (seconds) the camera circles once around a vertical axis at the room's
    centre (radius ``radius``, with a small vertical wave) while its heading swings out by
    ``yaw_amplitude`` and back, its pitch and roll sway a little; every part is periodic in
    ``s = 2 pi t / D``, so ``pose(D) == pose(0)``. A sequence of ``n`` frames at 30 Hz uses
    ``D = (n - 1) / 30``: its last frame is taken from the pose of its first, which is what a
    loop closure has to recognise. The seed sets the initial heading.
    """

    kind = "loop"

    def __init__(self, duration: float, seed: int = 0, radius: float = 0.3,
                 yaw_amplitude: float = 0.5):
        if not (np.isfinite(duration) and duration > 0):
            raise InputError(f"loop duration must be a positive number of seconds, got {duration!r}")
        if int(seed) != seed or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        self.duration = float(duration)
        self.seed = int(seed)
        self.radius = float(radius)
        self.yaw_amplitude = float(yaw_amplitude)
        rng = np.random.default_rng([self.seed, 78])
        self._yaw0 = float(rng.uniform(-np.pi, np.pi))
        self._centre = np.array(CAMERA_BOX_CENTRE)

    def _angles(self, s: float) -> tuple[float, float, float]:
        return (self._yaw0 + self.yaw_amplitude * np.sin(s), -0.3 + 0.08 * np.sin(2.0 * s),
                0.05 * np.sin(s))

    def pose(self, t: float) -> np.ndarray:
        """``T_world_cam`` at time ``t`` (seconds); periodic with period :attr:`duration`."""
        s = 2.0 * np.pi * float(t) / self.duration
        position = self._centre + np.array(
            [self.radius * (np.cos(s) - 1.0), self.radius * np.sin(s), 0.1 * np.sin(2.0 * s)]
        )
        yaw, pitch, roll = self._angles(s)
        return look_pose(position, yaw, pitch, roll)

    def poses(self, times) -> np.ndarray:
        return np.stack([self.pose(t) for t in np.asarray(times, dtype=np.float64).ravel()])

    def position_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        c, r = self._centre, self.radius
        return c + np.array([-2.0 * r, -r, -0.1]), c + np.array([0.0, r, 0.1])

    def speed_stats(self, times) -> dict:
        """Mean / max linear (m/s) and angular (deg/s) speed at ``times`` (central differences
        over 1 ms)."""
        times = np.asarray(times, dtype=np.float64).ravel()
        h = 1e-3
        lin, ang = [], []
        for t in times:
            a, b = self.pose(t - h), self.pose(t + h)
            lin.append(np.linalg.norm(b[:3, 3] - a[:3, 3]) / (2 * h))
            ang.append(np.degrees(np.linalg.norm(so3_log(a[:3, :3].T @ b[:3, :3]))) / (2 * h))
        return {"mean_linear_speed": float(np.mean(lin)), "max_linear_speed": float(np.max(lin)),
                "mean_angular_speed_deg": float(np.mean(ang)), "max_angular_speed_deg": float(np.max(ang))}
