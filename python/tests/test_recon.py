"""Tests of dense reconstruction: undistorted frames, pose lookup, TSDF fusion against the
analytic surfaces of a rendered scene, ``densevo run --mesh/--cloud`` and ``densevo fuse``.

The fusion tests need the optional extra [recon] (Open3D) and skip without it; the rest need
only numpy and the core.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import densevo
from densevo.io import CAMERA_PRESETS, CameraSpec, Trajectory, load_sequence, read_trajectory
from densevo.recon.frames import FrameUndistorter
from densevo.recon.tsdf import FusionOptions, poses_for_frames
from helpers import cli, write_room

FRAMES = 12
SEED = 3


pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    """12 frames at 320x240 of the synthetic room (noisy depth), with groundtruth.txt."""
    return write_room(tmp_path_factory, "recon", FRAMES, 320, 240, seed=SEED)


def surface_distances(points: np.ndarray, T_scene_map: np.ndarray = np.eye(4)) -> np.ndarray:
    """|distance| from points of a map (in the map's frame; ``T_scene_map`` takes them into the
    scene's world frame) to the nearest true surface of the scene."""
    from densevo import synth

    p = np.asarray(points) @ T_scene_map[:3, :3].T + T_scene_map[:3, 3]
    return np.abs(synth.Scene.default(SEED).signed_distance(p))


def mesh_vertices(mesh_path: Path) -> np.ndarray:
    o3d = pytest.importorskip("open3d", reason="needs the optional extra [recon] (Open3D)")
    vertices = np.asarray(o3d.io.read_triangle_mesh(str(mesh_path)).vertices)
    assert len(vertices) > 1000, f"{mesh_path}: only {len(vertices)} vertices"
    return vertices


# ------------------------------------------------------------------------------------------------
# frames and poses (no extra needed)


def test_undistorted_colour_agrees_with_the_cores_undistorted_intensity():
    cam = CAMERA_PRESETS["fr1"]
    assert cam.distortion is not None
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    # A smooth colour pattern, so bilinear resampling by both sides agrees closely.
    rgb = np.stack([128 + 100 * np.sin(u / 23.0), 128 + 100 * np.cos(v / 17.0),
                    128 + 80 * np.sin((u + v) / 31.0)], axis=-1).astype(np.uint8)
    depth = np.full((cam.height, cam.width), 10000, np.uint16)
    und = FrameUndistorter(cam)
    frame = und.frame(rgb, depth)
    colour = und.colour(rgb).astype(np.float64)
    luma = (0.299 * colour[..., 0] + 0.587 * colour[..., 1] + 0.114 * colour[..., 2]) / 255.0
    core = frame.intensity(0)
    inner = (slice(20, -20), slice(20, -20))
    assert np.median(np.abs(luma[inner] - core[inner])) < 1.0 / 255.0
    # Resampling made a difference: the raw image is not the undistorted one.
    raw = (0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]) / 255.0
    assert np.median(np.abs(raw[inner] - core[inner])) > 3.0 / 255.0
    z = und.depth(frame)
    assert z.dtype == np.float32 and np.all((z == 0) | (np.abs(z - 2.0) < 1e-6))


def test_colour_without_distortion_is_unchanged():
    cam = CameraSpec(100.0, 100.0, 31.5, 23.5, 64, 48)
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    assert np.array_equal(FrameUndistorter(cam).colour(rgb), rgb)


def test_poses_for_frames_takes_the_nearest_pose_within_the_limit_and_drops_failed():
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[:, 0, 3] = [0.0, 1.0, 2.0, 3.0]
    traj = Trajectory(np.array([10.0, 10.1, 10.2, 10.3]), poses)
    stamps = np.array([10.001, 10.09, 10.25, 10.5, 10.2])
    got = poses_for_frames(stamps, traj, max_difference=0.02)
    assert [i for i, _ in got] == [0, 1, 4]
    assert [T[0, 3] for _, T in got] == [0.0, 1.0, 2.0]
    got = poses_for_frames(stamps, traj, max_difference=0.02, failed_stamps=[10.09])
    assert [i for i, _ in got] == [0, 4]


@pytest.mark.parametrize("bad", [dict(voxel_size=0.0), dict(truncation=-1.0),
                                 dict(voxel_size=0.05, truncation=0.01), dict(every=0),
                                 dict(max_depth=float("nan"))])
def test_fusion_options_are_checked(bad):
    with pytest.raises(densevo.InputError):
        FusionOptions(**bad).validate()


# ------------------------------------------------------------------------------------------------
# without the extra


def test_mesh_without_open3d_fails_in_one_line_naming_the_extra(seq_dir, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", None)  # "import open3d" raises ImportError
    for command in (["run", seq_dir, "--mesh", "m.ply"], ["fuse", seq_dir,
                                                           seq_dir / "groundtruth.txt",
                                                           "--cloud", "c.ply"]):
        code, out, err = cli(capsys, *command)
        assert code == 1
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("densevo: error: ") and "densevo[recon]" in lines[0]
        assert not Path("m.ply").exists() and not Path("room.densevo.txt").exists()


# ------------------------------------------------------------------------------------------------
# fusion (extra [recon])


def test_fused_mesh_lies_on_the_true_surfaces_with_the_groundtruth(seq_dir, capsys):
    pytest.importorskip("open3d", reason="needs the optional extra [recon] (Open3D)")
    voxel = 0.02
    code, out, err = cli(capsys, "fuse", seq_dir, seq_dir / "groundtruth.txt", "--mesh", "gt.ply",
                         "--voxel-size", voxel, "--truncation", 4 * voxel)
    assert code == 0, err
    assert f"fused {FRAMES} frames" in err
    d = surface_distances(mesh_vertices(Path("gt.ply")))
    assert np.median(d) <= 1.5 * voxel, np.median(d)

    # The check can fail: the same depth fused along a trajectory shifted by 10 cm is not on the
    # surfaces.
    gt = read_trajectory(seq_dir / "groundtruth.txt")
    shifted = gt.transformed(np.array([[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0],
                                       [0, 0, 0, 1.0]]))
    from densevo.io import write_trajectory

    write_trajectory("shifted.txt", shifted)
    code, _, err = cli(capsys, "fuse", seq_dir, "shifted.txt", "--mesh", "shifted.ply",
                       "--voxel-size", voxel, "--truncation", 4 * voxel)
    assert code == 0, err
    assert np.median(surface_distances(mesh_vertices(Path("shifted.ply")))) > 1.5 * voxel


def test_run_mesh_and_cloud_along_the_estimated_trajectory(seq_dir, capsys):
    o3d = pytest.importorskip("open3d", reason="needs the optional extra [recon] (Open3D)")
    voxel = 0.02
    code, out, err = cli(capsys, "run", seq_dir, "-o", "est.txt", "--mesh", "est.ply",
                         "--cloud", "est_cloud.ply", "--voxel-size", voxel, "--truncation",
                         4 * voxel, "--json")
    assert code == 0, err
    summary = json.loads(out)
    rec = summary["reconstruction"]
    assert rec["fused_frames"] == FRAMES and rec["failed_not_fused"] == 0
    assert rec["mesh_vertices"] > 1000 and rec["cloud_points"] > 1000
    # The estimate starts at the identity: its world frame is the first camera's, which the
    # first ground-truth pose takes into the scene's frame (no alignment is fitted).
    T_scene_first = read_trajectory(seq_dir / "groundtruth.txt").poses[0]
    d = surface_distances(mesh_vertices(Path("est.ply")), T_scene_first)
    assert np.median(d) <= 1.5 * voxel, np.median(d)
    cloud = o3d.io.read_point_cloud("est_cloud.ply")
    assert len(cloud.points) == rec["cloud_points"]
    dc = surface_distances(np.asarray(cloud.points), T_scene_first)
    assert np.median(dc) <= 1.5 * voxel, np.median(dc)


def test_failed_frames_are_not_fused(seq_dir, tmp_path, capsys):
    pytest.importorskip("open3d", reason="needs the optional extra [recon] (Open3D)")
    import shutil

    from PIL import Image

    seq = tmp_path / "room_hole"
    shutil.copytree(seq_dir, seq)
    # Frame 5 without any depth: it fails ("no_depth") and must not be fused.
    depth_path = load_sequence(seq).depth_paths[5]
    Image.fromarray(np.zeros((240, 320), np.uint16)).save(depth_path)
    code, out, err = cli(capsys, "run", seq, "-o", "hole.txt", "--mesh", "hole.ply",
                         "--voxel-size", 0.03, "--truncation", 0.09, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["failures"] >= 1
    rec = summary["reconstruction"]
    assert rec["failed_not_fused"] == summary["failures"]
    assert rec["fused_frames"] == FRAMES - summary["failures"]
    # fuse with the run's trajectory reads its frames file and leaves the same frames out.
    code, _, err = cli(capsys, "fuse", seq, "hole.txt", "--mesh", "hole2.ply",
                       "--voxel-size", 0.03, "--truncation", 0.09)
    assert code == 0, err
    assert f"fused {FRAMES - summary['failures']} frames" in err


def test_fuse_reports_bad_input_in_one_line(seq_dir, tmp_path, capsys):
    pytest.importorskip("open3d", reason="needs the optional extra [recon] (Open3D)")
    cases = [
        (["fuse", seq_dir, seq_dir / "groundtruth.txt"], "--mesh"),
        (["fuse", seq_dir, seq_dir / "groundtruth.txt", "--mesh", tmp_path / "no" / "m.ply"],
         "does not exist"),
        (["fuse", seq_dir, seq_dir / "groundtruth.txt", "--mesh", "m.ply", "--voxel-size",
          0.05, "--truncation", 0.01], "truncation"),
        (["fuse", seq_dir, tmp_path / "missing.txt", "--mesh", "m.ply"], "missing.txt"),
    ]
    far = tmp_path / "far.txt"
    far.write_text("1.0 0 0 0 0 0 0 1\n")
    cases.append((["fuse", seq_dir, far, "--mesh", "m.ply"], "no frame"))
    for args, match in cases:
        code, _, err = cli(capsys, *args)
        assert code == 1, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("densevo: error: "), err
        assert match in lines[0], lines[0]
