"""``densevo fuse SEQ TRAJ --mesh out.ply``: TSDF fusion of a sequence's depth along a TUM
trajectory, and the ``--mesh`` / ``--cloud`` options of ``densevo run`` (the same fusion along
the trajectory just estimated).

Frames are matched to the trajectory by timestamp (nearest pose within ``--max-difference``).
Failed frames are not fused: after ``densevo run`` they are known from its frames file
(``<trajectory>.frames.csv``, also read by ``fuse`` when it lies beside the trajectory).
Needs the optional extra ``[recon]`` (Open3D); the check comes before any work is done.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..errors import InputError
from ..extras import require
from .argtypes import positive_float as _positive_float

__all__ = ["add_fusion_arguments", "add_parser", "check_fusion_args", "fuse_after_run"]



def add_fusion_arguments(p: argparse.ArgumentParser) -> None:
    """``--mesh``, ``--cloud`` and the fusion settings (shared by ``run`` and ``fuse``)."""
    g = p.add_argument_group("dense reconstruction (needs the extra [recon]: Open3D)")
    g.add_argument("--mesh", type=Path, default=None,
                   help="fuse the depth along the trajectory (TSDF) and write the mesh "
                        "(.ply, .obj, .stl, ...)")
    g.add_argument("--cloud", type=Path, default=None,
                   help="the same, written as a point cloud (.ply, .pcd, .xyz)")
    g.add_argument("--voxel-size", type=_positive_float, default=0.01, metavar="M",
                   help="TSDF voxel size in metres (default 0.01)")
    g.add_argument("--truncation", type=_positive_float, default=0.04, metavar="M",
                   help="TSDF truncation distance in metres (default 0.04)")
    g.add_argument("--fuse-max-depth", type=_positive_float, default=4.0, metavar="M",
                   help="do not fuse depths beyond this (metres, default 4)")


def fusion_requested(args: argparse.Namespace) -> bool:
    return getattr(args, "mesh", None) is not None or getattr(args, "cloud", None) is not None


def _fusion_options(args: argparse.Namespace) -> Any:
    from ..recon.tsdf import FusionOptions

    options = FusionOptions(voxel_size=args.voxel_size, truncation=args.truncation,
                            max_depth=args.fuse_max_depth)
    options.validate()
    return options


def check_fusion_args(args: argparse.Namespace) -> None:
    """Before any tracking: the extra is installed, the options are valid, the output folders
    exist (finding out after the run would waste it)."""
    if not fusion_requested(args):
        return
    flag = "--mesh" if args.mesh is not None else "--cloud"
    require("recon", flag)
    _fusion_options(args)
    for name in ("mesh", "cloud"):
        path = getattr(args, name)
        if path is not None and not path.parent.is_dir():
            raise InputError(f"cannot write {name} {path}: folder {path.parent} does not exist")


def _fuse_and_write(args: argparse.Namespace, sequence: Any, camera: Any, options: Any,
                    poses: List[Tuple[int, np.ndarray]], skipped_failed: int) -> Dict[str, Any]:
    from ..recon.tsdf import fuse_sequence, write_outputs
    from .progress import Progress

    err = sys.stderr
    progress = Progress(len(poses), "fusing", stream=err)
    count = {"n": 0}

    def on_frame(index: int) -> None:
        count["n"] += 1
        progress.update(count["n"])

    try:
        fusion = fuse_sequence(
            sequence, camera, poses, _fusion_options(args), depth_scale=options.depth_scale,
            min_depth=options.min_depth, max_depth=options.max_depth, on_frame=on_frame,
            feature="--mesh" if args.mesh is not None else "--cloud",
        )
    finally:
        progress.close()
    summary = write_outputs(fusion, args.mesh, args.cloud)
    summary["failed_not_fused"] = skipped_failed
    parts = [f"densevo: fused {fusion.frames} frames (voxel {args.voxel_size:g} m, truncation "
             f"{args.truncation:g} m; {skipped_failed} failed frames left out)"]
    if args.mesh is not None:
        parts.append(f"mesh {args.mesh} ({summary['mesh_vertices']} vertices, "
                     f"{summary['mesh_triangles']} triangles)")
    if args.cloud is not None:
        parts.append(f"cloud {args.cloud} ({summary['cloud_points']} points)")
    err.write("; ".join(parts) + "\n")
    return summary


def fuse_after_run(args: argparse.Namespace, sequence: Any, camera: Any, options: Any,
                   traj_path: Path) -> Optional[Dict[str, Any]]:
    """The ``--mesh`` / ``--cloud`` step of ``densevo run``: fuse along the poses just written
    (read back exactly from the frames file), leaving out failed frames. None when neither
    flag is given."""
    if not fusion_requested(args):
        return None
    from .sidecar import read_frames, sidecar_path

    _, results = read_frames(sidecar_path(traj_path))
    poses = [(int(r.index), r.T_world_cam) for r in results if r.ok]
    return _fuse_and_write(args, sequence, camera, options, poses,
                           sum(1 for r in results if not r.ok))


# ------------------------------------------------------------------------------------------------
# densevo fuse


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "fuse",
        parents=parents,
        help="fuse a sequence's depth along a trajectory into a mesh or point cloud (TSDF)",
        description=(
            "Fuse the depth images of a sequence along a TUM trajectory (any camera-to-world "
            "trajectory, e.g. densevo run's or groundtruth.txt) into a truncated signed distance "
            "volume and write its mesh and/or point cloud. Needs the extra [recon] (Open3D)."
        ),
    )
    p.add_argument("sequence", type=Path, help="sequence folder")
    p.add_argument("trajectory", type=Path, help="TUM trajectory (timestamp tx ty tz qx qy qz qw)")
    p.add_argument("--camera", default=None,
                   help="preset or fx,fy,cx,cy[,k1,k2,p1,p2,k3] (default: as densevo run)")
    p.add_argument("--depth-scale", type=_positive_float, default=None,
                   help="depth PNG units per metre (default 5000)")
    p.add_argument("--config", type=Path, default=None,
                   help="the config of the run (depth scale and depth range are taken from it)")
    p.add_argument("--max-difference", type=_positive_float, default=0.02, metavar="S",
                   help="largest time difference between a frame and its pose (s, default 0.02)")
    add_fusion_arguments(p)
    p.set_defaults(func=fuse_command)


def fuse_command(args: argparse.Namespace) -> int:
    from .. import io as dio
    from ..recon.tsdf import poses_for_frames
    from .config import build_options, read_config
    from .run import _image_size, resolve_camera
    from .sidecar import read_frames, sidecar_path

    if not fusion_requested(args):
        raise InputError("nothing to write: give --mesh FILE and/or --cloud FILE")
    check_fusion_args(args)
    config = read_config(args.config) if args.config is not None else None
    options = build_options(config, source=f"config {args.config}" if args.config else "options",
                            overrides={"depth_scale": args.depth_scale})
    sequence = dio.load_sequence(args.sequence)
    camera, _, warning = resolve_camera(sequence, args.camera,
                                        _image_size(sequence.rgb_paths[0]))
    if warning:
        sys.stderr.write(f"densevo: warning: {warning}\n")
    trajectory = dio.read_trajectory(args.trajectory)
    frames_file = sidecar_path(args.trajectory)
    failed: List[float] = []
    if frames_file.is_file():
        _, results = read_frames(frames_file)
        failed = [r.timestamp for r in results if not r.ok]
    poses = poses_for_frames(sequence.timestamps, trajectory, args.max_difference, failed)
    if not poses:
        raise InputError(
            f"no frame of {args.sequence} has a pose in {args.trajectory} within "
            f"{args.max_difference:g} s"
        )
    _fuse_and_write(args, sequence, camera, options, poses, len(failed))
    return 0
