"""Scene description for the synthetic renderer: a textured room and objects in it.

World frame: z up, floor at z = 0. Every primitive is defined in its own local
frame (centred at the origin) and placed by ``T_world_obj``, which may depend on
time for moving objects. Each primitive exposes

* ``intersect(o, dx, dy, dz)``: ray parameter of the first hit of rays
  ``o + t d`` given in the local frame (``o`` a 3-vector, ``d`` component arrays),
  ``inf`` where the ray misses;
* ``surface(px, py, pz)``: for local hit points, the face index, texel
  coordinates into that face's texture and the local unit normals (3, N), or
  ``None`` for flat-faced primitives, whose ``face_normals`` (F, 3) are used;
* ``signed_distance(p)``: Euclidean signed distance of local points (positive
  outside), used to check camera clearance.

Because rays are cast with unnormalised camera-frame directions ``(x, y, 1)``,
the ray parameter of a hit equals its z-depth in the camera.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Callable, Union

import numpy as np

from densevo.errors import InputError

from . import textures as tx
from .textures import MARGIN, TEXEL

PoseLike = Union[np.ndarray, Callable[[float], np.ndarray]]

_EPS_T = 1e-4  # ignore hits closer than 0.1 mm (self-intersection guard)


def _check_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{what} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(f"{what} must have an orthonormal, right-handed rotation block")
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-12:
        raise InputError(f"{what} must have last row [0, 0, 0, 1]")
    return T


def _texture(style: str, recipe: Callable[..., np.ndarray], width_m: float, height_m: float,
             rng: np.random.Generator, **kwargs) -> np.ndarray:
    """The texture of one face: ``recipe`` in the ``office`` style, else a smooth texture."""
    if style == "smooth":
        return tx.smooth_texture(width_m, height_m, rng, periodic_x=kwargs.get("periodic_x", False))
    if style != "office":
        raise InputError(f"texture must be one of {', '.join(tx.TEXTURE_STYLES)}, got {style!r}")
    return recipe(width_m, height_m, rng, **kwargs)


def translation(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Pose with translation ``(x, y, z)`` and rotation ``yaw`` radians about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = (x, y, z)
    return T


@dataclass
class Surface:
    """One textured face: a texture image and the two colours it blends between.

    The rendered albedo is ``colour_a + tex * (colour_b - colour_a)`` with ``tex``
    the bilinearly sampled texture value in [0, 1].
    """

    texture: np.ndarray
    colour_a: tuple[float, float, float]
    colour_b: tuple[float, float, float]


class Primitive:
    """Base class of scene objects; see the module docstring for the interface."""

    name: str = "primitive"
    surfaces: list[Surface]

    def __init__(self, pose: PoseLike, name: str | None = None):
        if callable(pose):
            self._pose_fn = pose
            _check_pose(pose(0.0), "pose(0.0)")
        else:
            fixed = _check_pose(pose, "pose").copy()
            self._pose_fn = lambda t: fixed
        if name is not None:
            self.name = name

    def T_world_obj(self, time: float = 0.0) -> np.ndarray:
        """Pose of the object at ``time`` (maps local points into the world)."""
        return np.asarray(self._pose_fn(float(time)), dtype=np.float64)

    def half_extents(self) -> np.ndarray:
        """Half extents of a local axis-aligned box containing the object."""
        raise NotImplementedError

    def corners(self) -> np.ndarray:
        """(8, 3) corners of the local bounding box."""
        h = self.half_extents()
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return signs * h


class Box(Primitive):
    """Solid box with half extents ``(hx, hy, hz)``; faces 0..5 = -x, +x, -y, +y, -z, +z."""

    name = "box"

    def __init__(self, half_extents: Sequence[float], pose: PoseLike, rng: np.random.Generator,
                 colours: Sequence[tuple], name: str | None = None, texture: str = "office"):
        super().__init__(pose, name)
        h = np.asarray(half_extents, dtype=np.float64)
        if h.shape != (3,) or not np.all(h > 0):
            raise InputError(f"half_extents must be three positive numbers, got {half_extents!r}")
        self.h = h
        sizes = [(2 * h[1], 2 * h[2])] * 2 + [(2 * h[0], 2 * h[2])] * 2 + [(2 * h[0], 2 * h[1])] * 2
        self.surfaces = [
            Surface(_texture(texture, tx.object_texture, w, hgt, rng), *colours[k % len(colours)])
            for k, (w, hgt) in enumerate(sizes)
        ]

    def half_extents(self) -> np.ndarray:
        return self.h

    def intersect(self, o, dx, dy, dz):
        # Slab method (Kay & Kajiya 1986): the ray is inside the box between the
        # largest entry and the smallest exit parameter over the three slabs.
        t_near = t_far = None
        for ok, dk, hk in zip(o, (dx, dy, dz), self.h):
            a = np.divide(float(-hk - ok), dk)
            b = np.divide(float(hk - ok), dk)
            lo = np.minimum(a, b)
            np.maximum(a, b, out=b)
            if t_near is None:
                t_near, t_far = lo, b
            else:
                np.maximum(t_near, lo, out=t_near)
                np.minimum(t_far, b, out=t_far)
        hit = (t_near <= t_far) & (t_near > _EPS_T)
        t_near[~hit] = np.inf
        return t_near

    #: Outward unit normal of each face (local frame); the renderer looks it up by face.
    face_normals = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], np.float32)

    def surface(self, px, py, pz):
        h = self.h
        # The face is where |p_k| / h_k is largest (= 1 on the surface).
        rx = np.abs(px) * float(1.0 / h[0])
        ry = np.abs(py) * float(1.0 / h[1])
        rz = np.abs(pz) * float(1.0 / h[2])
        on_y = ry > rx
        on_z = rz > np.maximum(rx, ry)
        on_y &= ~on_z
        on_x = ~(on_y | on_z)
        axis = on_y.view(np.int8) + 2 * on_z.view(np.int8)
        positive = np.where(on_z, pz, np.where(on_y, py, px)) > 0
        face = 2 * axis + positive.view(np.int8)
        s = np.where(on_x, py + float(h[1]), px + float(h[0]))
        t = np.where(on_z, py + float(h[1]), pz + float(h[2]))
        s *= 1.0 / TEXEL
        s += MARGIN
        t *= 1.0 / TEXEL
        t += MARGIN
        return face, s.astype(np.float32), t.astype(np.float32), None

    def signed_distance(self, p):
        q = np.abs(p) - self.h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside


class Sphere(Primitive):
    """Sphere of radius ``r``; textured through an equi-angular cube map (6 faces)."""

    name = "sphere"

    def __init__(self, radius: float, pose: PoseLike, rng: np.random.Generator,
                 colours: Sequence[tuple], name: str | None = None, texture: str = "office"):
        super().__init__(pose, name)
        if not radius > 0:
            raise InputError(f"radius must be positive, got {radius!r}")
        self.r = float(radius)
        side = 0.5 * np.pi * self.r  # arc length of one cube-map face edge
        self.surfaces = [Surface(_texture(texture, tx.object_texture, side, side, rng), *colours[k % len(colours)])
                         for k in range(6)]

    def half_extents(self) -> np.ndarray:
        return np.full(3, self.r)

    def intersect(self, o, dx, dy, dz):
        # |o + t d|^2 = r^2  ->  a t^2 + 2 b t + c = 0, nearest root (-b - sqrt(b^2 - a c)) / a.
        ox, oy, oz = (float(v) for v in o)
        a = dx * dx + dy * dy + dz * dz
        b = ox * dx + oy * dy + oz * dz
        c = ox * ox + oy * oy + oz * oz - self.r * self.r
        disc = b * b - a * c
        miss = disc < 0
        np.sqrt(np.maximum(disc, 0.0, out=disc), out=disc)
        t = (-b - disc) / a
        t[miss | (t <= _EPS_T)] = np.inf
        return t

    def surface(self, px, py, pz):
        ax_, ay_, az_ = np.abs(px), np.abs(py), np.abs(pz)
        axis = (ay_ > ax_).astype(np.int8)
        axis[az_ > np.maximum(ax_, ay_)] = 2
        major = np.where(axis == 0, ax_, np.where(axis == 1, ay_, az_))
        pos = np.where(axis == 0, px, np.where(axis == 1, py, pz)) > 0
        face = 2 * axis + pos
        u = np.where(axis == 0, py, px) / major
        v = np.where(axis == 2, py, pz) / major
        # Equi-angular cube map: texel spacing is close to uniform arc length.
        scale = self.r / TEXEL
        s = (np.arctan(u) + 0.25 * np.pi) * scale + MARGIN
        t = (np.arctan(v) + 0.25 * np.pi) * scale + MARGIN
        normal = np.stack([px, py, pz]).astype(np.float32) / self.r
        return face, s.astype(np.float32), t.astype(np.float32), normal

    def signed_distance(self, p):
        return np.linalg.norm(p, axis=-1) - self.r


class Cylinder(Primitive):
    """Closed cylinder along local z: radius ``r``, half height ``hz``; faces side, top, bottom."""

    name = "cylinder"

    def __init__(self, radius: float, half_height: float, pose: PoseLike, rng: np.random.Generator,
                 colours: Sequence[tuple], name: str | None = None, texture: str = "office"):
        super().__init__(pose, name)
        if not (radius > 0 and half_height > 0):
            raise InputError(f"radius and half_height must be positive, got {radius!r}, {half_height!r}")
        self.r, self.hz = float(radius), float(half_height)
        side = _texture(texture, tx.object_texture, 2 * np.pi * self.r, 2 * self.hz, rng, periodic_x=True)
        self._n_around = side.shape[1] - 1
        cap = 2 * self.r
        self.surfaces = [Surface(side, *colours[0])] + [
            Surface(_texture(texture, tx.object_texture, cap, cap, rng), *colours[(k + 1) % len(colours)])
            for k in range(2)
        ]

    def half_extents(self) -> np.ndarray:
        return np.array([self.r, self.r, self.hz])

    def intersect(self, o, dx, dy, dz):
        ox, oy, oz = (float(v) for v in o)
        r, hz = self.r, self.hz
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        c = ox * ox + oy * oy - r * r
        disc = b * b - a * c
        miss = disc < 0
        np.sqrt(np.maximum(disc, 0.0, out=disc), out=disc)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-b - disc) / a
        z = oz + t * dz
        t[miss | ~(t > _EPS_T) | (np.abs(z) > hz)] = np.inf
        if abs(oz) > hz:  # only the cap facing the camera can be the first hit
            zc = np.copysign(hz, oz)
            tc = (zc - oz) / dz
            x = ox + tc * dx
            y = oy + tc * dy
            ok = (tc > _EPS_T) & (x * x + y * y <= r * r)
            np.minimum(t, np.where(ok, tc, np.inf), out=t)
        return t

    def surface(self, px, py, pz):
        rho = np.sqrt(px * px + py * py)
        on_side = np.abs(rho - self.r) < np.abs(np.abs(pz) - self.hz)
        face = np.where(on_side, 0, np.where(pz > 0, 1, 2)).astype(np.int8)
        ang = np.arctan2(py, px) * (0.5 / np.pi) + 0.5
        s_side = np.minimum(ang * self._n_around, self._n_around - 1e-3)
        t_side = (pz + self.hz) * (1.0 / TEXEL) + MARGIN
        s_cap = (px + self.r) * (1.0 / TEXEL) + MARGIN
        t_cap = (py + self.r) * (1.0 / TEXEL) + MARGIN
        s = np.where(on_side, s_side, s_cap)
        t = np.where(on_side, t_side, t_cap)
        rho_safe = np.maximum(rho, 1e-9)
        normal = np.stack([
            np.where(on_side, px / rho_safe, 0.0),
            np.where(on_side, py / rho_safe, 0.0),
            np.where(on_side, 0.0, np.sign(pz)),
        ]).astype(np.float32)
        return face, s.astype(np.float32), t.astype(np.float32), normal

    def signed_distance(self, p):
        rho = np.linalg.norm(p[..., :2], axis=-1) - self.r
        dz = np.abs(p[..., 2]) - self.hz
        outside = np.hypot(np.maximum(rho, 0.0), np.maximum(dz, 0.0))
        return outside + np.minimum(np.maximum(rho, dz), 0.0)


class Room:
    """Axis-aligned box interior from ``lo`` to ``hi`` (world frame).

    Faces 0..5: wall at x = lo, x = hi, y = lo, y = hi, floor (z = lo), ceiling
    (z = hi). Texture coordinates are the two in-plane world coordinates measured
    from ``lo``.
    """

    name = "room"

    def __init__(self, lo: Sequence[float], hi: Sequence[float], rng: np.random.Generator,
                 texture: str = "office"):
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        if self.lo.shape != (3,) or self.hi.shape != (3,) or not np.all(self.hi - self.lo > 0.5):
            raise InputError("room lo/hi must be 3-vectors with hi - lo > 0.5 m on every axis")
        L = self.hi - self.lo
        beige = ((0.26, 0.24, 0.20), (0.80, 0.76, 0.68))
        blue = ((0.18, 0.22, 0.27), (0.70, 0.76, 0.80))
        green = ((0.20, 0.25, 0.19), (0.74, 0.80, 0.70))
        wood = ((0.19, 0.12, 0.07), (0.66, 0.48, 0.32))
        ceiling = ((0.30, 0.30, 0.31), (0.93, 0.93, 0.91))
        t = texture
        self.surfaces = [
            Surface(_texture(t, tx.wall_texture, L[1], L[2], rng, bookshelf=True), *beige),
            Surface(_texture(t, tx.wall_texture, L[1], L[2], rng), *blue),
            Surface(_texture(t, tx.wall_texture, L[0], L[2], rng), *green),
            Surface(_texture(t, tx.wall_texture, L[0], L[2], rng, bookshelf=True), *beige),
            Surface(_texture(t, tx.floor_texture, L[0], L[1], rng), *wood),
            Surface(_texture(t, tx.ceiling_texture, L[0], L[1], rng), *ceiling),
        ]
        self.normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)

    def signed_distance(self, p_world):
        """Distance to the nearest wall, positive inside the room."""
        p = np.asarray(p_world, dtype=np.float64)
        return np.minimum((p - self.lo).min(axis=-1), (self.hi - p).min(axis=-1))

    def contains(self, p_world) -> np.ndarray:
        p = np.asarray(p_world, dtype=np.float64)
        return np.all((p > self.lo) & (p < self.hi), axis=-1)


@dataclass
class Atlas:
    """All face textures of a scene packed into one 2-D array for gathering.

    Textures are shelf-packed into rows of a fixed width ``stride``, so texel
    ``(i, j)`` of surface ``s`` is element ``k = base[s] + j * stride + i``.
    ``pairs[k]`` holds texels ``k`` and ``k + 1`` (real and imaginary part of a
    complex64), so the four bilinear taps are two gathers at ``k`` and
    ``k + stride``. Surface 0 is
    the background (no hit, black). ``label[s]`` is the scene label of the
    surface's owner (-1 background, 0 room, k + 1 for ``objects[k]``);
    ``first[o]`` is the first surface index of owner label ``o``.
    """

    pairs: np.ndarray
    stride: int
    base: np.ndarray
    colour_a: np.ndarray
    colour_d: np.ndarray
    label: np.ndarray
    first: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Per-channel contiguous copies: small-table gathers are fastest that way.
        self.colour_a_t = np.ascontiguousarray(self.colour_a.T)
        self.colour_d_t = np.ascontiguousarray(self.colour_d.T)


class Scene:
    """A room (optional) and a list of primitives, with a fixed directional light.

    Labels used by the renderer: -1 nothing hit, 0 the room, ``k + 1`` for
    ``objects[k]``. ``moving_label`` is the label of the independently moving
    object, if any.
    """

    def __init__(self, room: Room | None, objects: Sequence[Primitive],
                 light_dir: Sequence[float] = (0.35, -0.25, 1.0), ambient: float = 0.70,
                 diffuse: float = 0.30, moving_label: int | None = None):
        self.room = room
        self.objects = tuple(objects)  # immutable: default scenes are shared through a cache
        light = np.asarray(light_dir, dtype=np.float64)
        if light.shape != (3,) or not np.linalg.norm(light) > 0:
            raise InputError("light_dir must be a non-zero 3-vector")
        self.light_dir = light / np.linalg.norm(light)
        self.ambient = float(ambient)
        self.diffuse = float(diffuse)
        self.moving_label = moving_label
        self._atlas: Atlas | None = None

    # -- construction ------------------------------------------------------------

    @classmethod
    def default(cls, seed: int = 0, texture: str = "office", contrast: float = 1.0) -> Scene:
        """The standard office room (6 x 5 x 3 m) with eight objects; textures from ``seed``.

        ``texture``: ``"office"`` (posters, books, planks, ceiling tiles) or ``"smooth"``
        (slowly varying paint on every surface, :func:`~densevo.synth.textures.smooth_texture`).
        ``contrast`` in (0, 1] scales the albedo range of every surface about its middle
        (``colour_a`` and ``colour_b`` move towards their mean), so the image gradients scale by
        about that factor while the mean brightness stays.

        Cached per (seed, texture, contrast) (textures are read-only, so sharing is safe).
        """
        if int(seed) != seed or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        if texture not in tx.TEXTURE_STYLES:
            raise InputError(f"texture must be one of {', '.join(tx.TEXTURE_STYLES)}, got {texture!r}")
        if not (isinstance(contrast, (int, float)) and 0 < contrast <= 1):
            raise InputError(f"contrast must be a number in (0, 1], got {contrast!r}")
        return _default_scene(int(seed), texture, float(contrast))

    def with_moving_object(self, pose: PoseLike, half_extents: Sequence[float] = (0.3, 0.3, 0.3),
                           seed: int = 0) -> Scene:
        """A copy of this scene with an extra textured box whose pose follows ``pose(t)``."""
        rng = np.random.default_rng([int(seed), 9001])
        box = Box(half_extents, pose, rng, [((0.35, 0.05, 0.05), (0.95, 0.55, 0.20)),
                                            ((0.05, 0.12, 0.35), (0.45, 0.75, 0.95)),
                                            ((0.10, 0.30, 0.08), (0.70, 0.90, 0.35))],
                  name="moving_box")
        scene = Scene(self.room, list(self.objects) + [box], self.light_dir, self.ambient, self.diffuse,
                      moving_label=len(self.objects) + 1)
        return scene

    # -- queries -------------------------------------------------------------------

    def signed_distance(self, points_world, time: float = 0.0, include_moving: bool = True) -> np.ndarray:
        """Distance from world points (..., 3) to the nearest surface (room walls or objects)."""
        p = np.asarray(points_world, dtype=np.float64)
        d = np.full(p.shape[:-1], np.inf)
        if self.room is not None:
            d = np.minimum(d, self.room.signed_distance(p))
        for k, obj in enumerate(self.objects):
            if not include_moving and self.moving_label == k + 1:
                continue
            T = obj.T_world_obj(time)
            p_l = (p - T[:3, 3]) @ T[:3, :3]
            d = np.minimum(d, obj.signed_distance(p_l))
        return d

    @property
    def atlas(self) -> Atlas:
        if self._atlas is None:
            self._atlas = _build_atlas(self)
        return self._atlas

    def describe(self) -> list[str]:
        """One line per primitive (for reports and the CLI)."""
        lines = []
        if self.room is not None:
            L = self.room.hi - self.room.lo
            lines.append(f"room {L[0]:.1f} x {L[1]:.1f} x {L[2]:.1f} m")
        for k, obj in enumerate(self.objects):
            c = obj.T_world_obj(0.0)[:3, 3]
            lines.append(f"{obj.name} ({obj.__class__.__name__.lower()}) at "
                         f"({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) size {2 * obj.half_extents().round(3)}"
                         + (" [moving]" if self.moving_label == k + 1 else ""))
        return lines


def _build_atlas(scene: Scene) -> Atlas:
    owners: list[tuple[int, list[Surface]]] = []
    if scene.room is not None:
        owners.append((0, scene.room.surfaces))
    for k, obj in enumerate(scene.objects):
        owners.append((k + 1, obj.surfaces))
    textures = [np.zeros((2, 2), np.float32)]
    col_a, col_d, label, first = [np.zeros(3)], [np.zeros(3)], [-1], {}
    for owner, surfaces in owners:
        first[owner] = len(textures)
        for s in surfaces:
            textures.append(s.texture)
            a = np.asarray(s.colour_a, float)
            col_a.append(a)
            col_d.append(np.asarray(s.colour_b, float) - a)
            label.append(owner)
    # Shelf packing, tallest first: rows of height of their first texture.
    stride = max(t.shape[1] for t in textures)
    order = sorted(range(len(textures)), key=lambda k: -textures[k].shape[0])
    place = [None] * len(textures)
    x = y = shelf_h = 0
    for k in order:
        h, w = textures[k].shape
        if x + w > stride:
            x, y, shelf_h = 0, y + shelf_h, 0
        place[k] = (y, x)
        x += w
        shelf_h = max(shelf_h, h)
    rows = y + shelf_h + 1  # one spare row: taps at +stride never leave the array
    if rows * stride >= 2**31:
        raise InputError("scene textures exceed the 2^31 texel atlas limit")
    data = np.zeros((rows, stride), np.float32)
    base = np.zeros(len(textures), np.intp)
    for k, tex in enumerate(textures):
        y, x = place[k]
        data[y:y + tex.shape[0], x:x + tex.shape[1]] = tex
        base[k] = y * stride + x
    data = data.ravel()
    # Horizontal texel pairs (data[i], data[i + 1]) as one 8-byte element: a bilinear
    # lookup then needs two gathers instead of four.
    pairs = np.empty((data.size, 2), np.float32)
    pairs[:, 0] = data
    pairs[:-1, 1] = data[1:]
    pairs[-1, 1] = 0.0
    pairs = pairs.view(np.complex64).ravel()
    pairs.flags.writeable = False
    return Atlas(pairs, stride, base, np.array(col_a, np.float32), np.array(col_d, np.float32),
                 np.array(label, np.int16), first)


# ---------------------------------------------------------------------------
# The default scene
# ---------------------------------------------------------------------------

#: Room extent of the default scene (world frame, metres).
ROOM_LO = (-3.0, -2.5, 0.0)
ROOM_HI = (3.0, 2.5, 3.0)

_RED = ((0.30, 0.06, 0.05), (0.88, 0.40, 0.30))
_BLUE = ((0.05, 0.10, 0.28), (0.42, 0.62, 0.92))
_GREEN = ((0.07, 0.22, 0.08), (0.55, 0.82, 0.45))
_YELLOW = ((0.35, 0.28, 0.04), (0.95, 0.85, 0.35))
_GREY = ((0.12, 0.12, 0.13), (0.75, 0.76, 0.78))
_WOOD = ((0.22, 0.13, 0.06), (0.78, 0.58, 0.36))
_WHITE = ((0.35, 0.35, 0.34), (0.95, 0.95, 0.92))


def _scale_contrast(surfaces: Sequence[Surface], contrast: float) -> None:
    """Move the two colours of every surface towards their mean: albedo range times ``contrast``."""
    for s in surfaces:
        a, b = np.asarray(s.colour_a, float), np.asarray(s.colour_b, float)
        mid, half = 0.5 * (a + b), 0.5 * contrast * (b - a)
        s.colour_a, s.colour_b = tuple(mid - half), tuple(mid + half)


@functools.lru_cache(maxsize=4)
def _default_scene(seed: int, texture: str = "office", contrast: float = 1.0) -> Scene:
    def rng(k):
        return np.random.default_rng([seed, k])

    t = texture
    room = Room(ROOM_LO, ROOM_HI, rng(0), texture=t)
    objects: list[Primitive] = [
        Box((0.65, 0.35, 0.375), translation(2.28, 0.55, 0.375), rng(1), [_WOOD, _WOOD, _GREY], name="desk", texture=t),
        Sphere(0.17, translation(2.20, 0.40, 0.75 + 0.17), rng(2), [_YELLOW, _RED], name="ball_on_desk", texture=t),
        Box((0.25, 0.30, 0.90), translation(-2.70, -1.80, 0.90), rng(3), [_GREY, _BLUE], name="cabinet", texture=t),
        Box((0.30, 0.30, 0.30), translation(0.90, -2.00, 0.30, yaw=0.45), rng(4), [_WOOD, _YELLOW],
            name="crate", texture=t),
        Sphere(0.35, translation(-0.30, 1.85, 0.35), rng(5), [_RED, _BLUE, _GREEN], name="ball", texture=t),
        Cylinder(0.25, 0.55, translation(-2.20, 1.55, 0.55), rng(6), [_BLUE, _GREY], name="bin", texture=t),
        Box((0.40, 0.25, 0.175), translation(0.45, -0.20, 0.175, yaw=0.3), rng(7), [_WHITE, _GREEN],
            name="low_table", texture=t),
        Box((0.18, 0.60, 1.00), translation(-2.78, 0.60, 1.00), rng(8), [_WOOD, _WHITE], name="shelf", texture=t),
    ]
    if contrast != 1.0:
        _scale_contrast(room.surfaces, contrast)
        for obj in objects:
            _scale_contrast(obj.surfaces, contrast)
    return Scene(room, objects)
