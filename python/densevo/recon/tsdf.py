"""Dense reconstruction: the depth of a sequence fused along a camera trajectory into a truncated
signed distance function (Curless and Levoy, SIGGRAPH 1996; KinectFusion, Newcombe et al., ISMAR
2011), kept in Open3D's ``VoxelBlockGrid`` (voxel hashing, the tensor API), from which a
triangle mesh (marching cubes) or a point cloud is extracted. (Open3D 0.20's legacy
``ScalableTSDFVolume`` extracted nothing from the same input here, hence the tensor API.)

Frames are fused in the undistorted pinhole camera of the tracker (:mod:`densevo.recon.frames`):
the depth is the core's undistorted depth, the intrinsics are the camera's ``fx, fy, cx, cy``.
Failed frames (whose pose is only a prediction) are not fused.

Open3D is the optional extra ``[recon]``; it is imported when a :class:`TsdfFusion` is made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import InputError
from ..extras import require
from ..io.camera_presets import CameraSpec
from ..io.trajectory import Trajectory
from .frames import FrameUndistorter

__all__ = ["FusionOptions", "TsdfFusion", "fuse_sequence", "poses_for_frames", "write_outputs"]


@dataclass
class FusionOptions:
    """Settings of the TSDF fusion.

    Attributes:
        voxel_size: edge of a voxel (metres). 1 cm suits Kinect-class cameras at 0.5-4 m.
        truncation: the signed distance is truncated at this distance from the surface
            (metres); a few voxels, and more than the depth noise (Kinect: about 1.5 cm at 3 m).
        max_depth: depths beyond this are not fused (metres): the noise of structured-light and
            time-of-flight depth grows with the square of the distance.
        min_weight: the surface is extracted only where at least this many frames saw it
            (Open3D's default of 3 drops the speckles of single frames).
        every: fuse every n-th frame of the trajectory (1: all).
    """

    voxel_size: float = 0.01
    truncation: float = 0.04
    max_depth: float = 4.0
    min_weight: float = 3.0
    every: int = 1

    def validate(self) -> None:
        for name in ("voxel_size", "truncation", "max_depth", "min_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"fusion option {name}: expected a positive number, got {value!r}")
        if self.truncation < self.voxel_size:
            raise InputError(
                f"fusion option truncation ({self.truncation:g} m) must be at least the voxel "
                f"size ({self.voxel_size:g} m)"
            )
        if int(self.every) != self.every or self.every < 1:
            raise InputError(
                f"fusion option every: expected a positive integer, got {self.every!r}")


class TsdfFusion:
    """A TSDF volume of one camera (undistorted intrinsics of ``camera``).

    ``integrate(colour, depth, T_world_cam)`` fuses one frame: ``colour`` ``(H, W, 3)`` uint8,
    ``depth`` ``(H, W)`` float32 metres along the optical axis (0 = missing), both in the
    undistorted image; ``T_world_cam`` the camera-to-world pose.
    """

    def __init__(self, camera: CameraSpec, options: Optional[FusionOptions] = None,
                 feature: str = "TSDF fusion") -> None:
        self.options = FusionOptions() if options is None else options
        self.options.validate()
        o3d = require("recon", feature)
        self._o3d = o3d
        o3c = o3d.core
        self._device = o3c.Device("CPU:0")
        # Blocks of 8^3 voxels (8 cm at 1 cm): small enough that the band around the surface
        # holds few empty voxels; the hash map grows as the scene does.
        self._grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
            attr_channels=((1), (1), (3)),
            voxel_size=float(self.options.voxel_size), block_resolution=8,
            block_count=20000, device=self._device,
        )
        K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])
        self._K = o3c.Tensor(K, o3c.float64)
        self.size = (int(camera.width), int(camera.height))
        #: number of frames fused
        self.frames = 0

    def integrate(self, colour: np.ndarray, depth: np.ndarray, T_world_cam: np.ndarray) -> None:
        o3d = self._o3d
        o3c = o3d.core
        w, h = self.size
        if colour.shape[:2] != (h, w) or depth.shape != (h, w):
            raise InputError(
                f"fusion: images of shape {colour.shape[:2]} / {depth.shape} do not match the "
                f"camera's {w}x{h}"
            )
        o = self.options
        # Open3D takes the extrinsic matrix world -> camera.
        extrinsic = o3c.Tensor(np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64)),
                               o3c.float64)
        z = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(depth, dtype=np.float32)))
        rgb = o3d.t.geometry.Image(o3c.Tensor(
            np.ascontiguousarray(colour[..., :3], dtype=np.float32) / 255.0))
        trunc = float(o.truncation) / float(o.voxel_size)
        blocks = self._grid.compute_unique_block_coordinates(
            z, self._K, extrinsic, 1.0, float(o.max_depth), trunc)
        self._grid.integrate(blocks, z, rgb, self._K, self._K, extrinsic, 1.0,
                             float(o.max_depth), trunc)
        self.frames += 1

    def mesh(self) -> Any:
        """The triangle mesh of the zero level set (marching cubes) of the voxels seen by at
        least ``min_weight`` frames (``open3d.geometry.TriangleMesh``, coloured, with vertex
        normals)."""
        mesh = self._grid.extract_triangle_mesh(
            weight_threshold=float(self.options.min_weight)).to_legacy()
        mesh.compute_vertex_normals()
        return mesh

    def cloud(self) -> Any:
        """The surface points of the same voxels (``open3d.geometry.PointCloud``, coloured)."""
        return self._grid.extract_point_cloud(
            weight_threshold=float(self.options.min_weight)).to_legacy()


def poses_for_frames(
    frame_stamps: np.ndarray, trajectory: Trajectory, max_difference: float = 0.02,
    failed_stamps: Sequence[float] = (),
) -> List[Tuple[int, np.ndarray]]:
    """``(frame index, T_world_cam)`` for every frame whose timestamp has a pose of
    ``trajectory`` within ``max_difference`` seconds (the nearest one); frames at a stamp of
    ``failed_stamps`` (within 1e-6 s) are left out."""
    stamps = np.asarray(frame_stamps, dtype=np.float64)
    if len(trajectory) == 0:
        return []
    order = np.argsort(trajectory.timestamps, kind="stable")
    ts = trajectory.timestamps[order]
    failed = np.sort(np.asarray(list(failed_stamps), dtype=np.float64))
    out: List[Tuple[int, np.ndarray]] = []
    pos = np.searchsorted(ts, stamps)
    for i, (t, p) in enumerate(zip(stamps, pos)):
        candidates = [k for k in (p - 1, p) if 0 <= k < len(ts)]
        k = min(candidates, key=lambda c: abs(ts[c] - t))
        if abs(ts[k] - t) > max_difference:
            continue
        if failed.size:
            j = np.searchsorted(failed, t)
            if any(0 <= q < failed.size and abs(failed[q] - t) <= 1e-6 for q in (j - 1, j)):
                continue
        out.append((i, trajectory.poses[order[k]]))
    return out


def fuse_sequence(
    sequence: Any,
    camera: CameraSpec,
    poses: Iterable[Tuple[int, np.ndarray]],
    options: Optional[FusionOptions] = None,
    *,
    depth_scale: float = 5000.0,
    min_depth: float = 0.1,
    max_depth: float = 10.0,
    on_frame: Optional[Callable[[int], Any]] = None,
    feature: str = "TSDF fusion",
) -> TsdfFusion:
    """Fuse the frames ``index`` of ``sequence`` (anything with ``read_frame(index) -> (rgb,
    raw depth)``) at the poses given, ``(index, T_world_cam)``. ``depth_scale``, ``min_depth``
    and ``max_depth`` are the tracker's (:class:`densevo.OdometryOptions`); the fusion's own
    ``max_depth`` cuts further."""
    fusion = TsdfFusion(camera, options, feature=feature)
    undistort = FrameUndistorter(camera, depth_scale, min_depth, max_depth)
    every = int(fusion.options.every)
    for n, (index, T_world_cam) in enumerate(poses):
        if n % every:
            continue
        rgb, raw_depth = sequence.read_frame(index)
        frame = undistort.frame(rgb, raw_depth)
        fusion.integrate(undistort.colour(rgb), undistort.depth(frame), T_world_cam)
        if on_frame is not None:
            on_frame(index)
    return fusion


def write_outputs(fusion: TsdfFusion, mesh: Optional[Path] = None,
                  cloud: Optional[Path] = None) -> Dict[str, Any]:
    """Write the mesh and/or the cloud (format from the suffix: .ply, .obj, .stl, ... for
    meshes; .ply, .pcd, .xyz for clouds). Returns their sizes, for the report."""
    o3d = fusion._o3d
    summary: Dict[str, Any] = {"fused_frames": fusion.frames}
    if mesh is not None:
        m = fusion.mesh()
        if not o3d.io.write_triangle_mesh(str(mesh), m):
            raise InputError(f"cannot write mesh {mesh}")
        summary.update(mesh=str(mesh), mesh_vertices=len(m.vertices),
                       mesh_triangles=len(m.triangles))
    if cloud is not None:
        c = fusion.cloud()
        if not o3d.io.write_point_cloud(str(cloud), c):
            raise InputError(f"cannot write point cloud {cloud}")
        summary.update(cloud=str(cloud), cloud_points=len(c.points))
    return summary
