#!/usr/bin/env python3
"""Render a fused mesh and the camera trajectory to a PNG, without a display.

    python scripts/mesh_picture.py MESH.ply TRAJECTORY.txt OUT.png [--size 900x600]

The mesh (vertex colours, e.g. from ``densevo run --mesh``) is seen by a virtual pinhole camera
placed behind and above the trajectory's first camera, looking at the middle of the mesh;
triangles are shaded by their normal (Lambert, light from the viewer) and drawn back to front
with matplotlib (painter's algorithm). The trajectory (``T_world_cam`` positions) is drawn on
top in orange. Needs Open3D (to read the mesh) and matplotlib.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def look_at(eye: np.ndarray, target: np.ndarray, down: np.ndarray) -> np.ndarray:
    """``T_cam_world`` of a camera at ``eye`` looking at ``target`` (x right, y down, z
    forward), with image-down roughly along ``down``."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, down)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ eye
    return T


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mesh")
    ap.add_argument("trajectory")
    ap.add_argument("out")
    ap.add_argument("--size", default="900x600")
    ap.add_argument("--back", type=float, default=0.8, help="metres behind the first camera")
    ap.add_argument("--up", type=float, default=0.3, help="metres above the first camera")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import open3d as o3d
    from matplotlib.collections import PolyCollection

    sys.path.insert(0, "python")
    from densevo.io import read_trajectory

    width, height = (int(v) for v in args.size.lower().split("x"))
    mesh = o3d.io.read_triangle_mesh(args.mesh)
    V = np.asarray(mesh.vertices)
    F = np.asarray(mesh.triangles)
    C = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else np.full_like(V, 0.7)
    traj = read_trajectory(args.trajectory)
    P = traj.positions

    T0 = traj.poses[0]
    forward, down = T0[:3, 2], T0[:3, 1]
    eye = T0[:3, 3] - args.back * forward - args.up * down
    target = np.median(V, axis=0)
    T_cam_world = look_at(eye, target, down)
    f = 0.65 * width
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])

    def project(X):
        p = X @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        uv = p[:, :2] / p[:, 2:3] * f + K[:2, 2]
        return uv, p[:, 2]

    uv, z = project(V)
    tri_uv = uv[F]
    tri_z = z[F].mean(axis=1)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    centre = V[F].mean(axis=1)
    view = eye - centre
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    shade = 0.35 + 0.65 * np.abs(np.sum(n * view, axis=1))
    colour = np.clip(C[F].mean(axis=1) * shade[:, None], 0, 1)
    keep = (z[F].min(axis=1) > 0.05) & np.all(np.isfinite(tri_uv), axis=(1, 2))
    order = np.argsort(-tri_z[keep])

    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.add_collection(PolyCollection(tri_uv[keep][order], facecolors=colour[keep][order],
                                     edgecolors="none", antialiased=False))
    puv, pz = project(P)
    ax.plot(puv[pz > 0, 0], puv[pz > 0, 1], color="#ff9900", lw=2.0)
    ax.plot(puv[:1, 0], puv[:1, 1], "o", color="#ff9900", ms=5)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_facecolor("white")
    ax.axis("off")
    fig.savefig(args.out, dpi=100, facecolor="white")
    print(f"{args.out}: {int(keep.sum())} triangles, {len(P)} poses")
    return 0


if __name__ == "__main__":
    sys.exit(main())
