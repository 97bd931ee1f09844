"""Tests of the dataloaders (densevo.io.loaders): every format from rendered frames, the errors,
the fallback and plausibility warnings, and that a 7-Scenes folder tracks exactly like the same
frames in TUM layout."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from densevo.cli import main
from densevo.errors import InputError
from densevo.io import load_sequence, read_depth, read_rgb, read_trajectory
from densevo.io import loaders
from densevo.io.loaders.frames import SEVEN_SCENES_CAMERA, FramesFolder
from densevo.io.loaders.icl import IclSequence
from helpers import write_room

FRAMES = 12


pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def room(tmp_path_factory) -> Path:
    """12 rendered frames at 320x240 in TUM layout, with camera.txt and groundtruth.txt."""
    return write_room(tmp_path_factory, "loaders", FRAMES, 320, 240, seed=3)


def save_png(array: np.ndarray, path: Path) -> None:
    Image.fromarray(array).save(path)


def to_frames_folder(room: Path, out: Path, intrinsics: bool = True, ext: str = "png") -> Path:
    """The frames of ``room`` as 7-Scenes ships them: colour, depth in millimetres, poses."""
    seq = load_sequence(room)
    out.mkdir()
    gt = seq.groundtruth
    for k in range(len(seq)):
        rgb, depth = seq.read_frame(k)
        if ext == "png":
            shutil.copy(seq.rgb_paths[k], out / f"frame-{k:06d}.color.png")
        else:
            Image.fromarray(rgb).save(out / f"frame-{k:06d}.color.{ext}", quality=95)
        mm = np.round(depth.astype(np.float64) / 5.0).astype(np.uint16)  # 1/5000 m -> mm
        save_png(mm, out / f"frame-{k:06d}.depth.png")
        T = gt.poses[int(np.argmin(np.abs(gt.timestamps - seq.timestamps[k])))]
        np.savetxt(out / f"frame-{k:06d}.pose.txt", T)
    if intrinsics:
        fx, fy, cx, cy = np.loadtxt(room / "camera.txt")[:4]
        np.savetxt(out / "camera-intrinsics.txt", [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    return out


def frames_to_tum(frames: Path, out: Path) -> Path:
    """The same frames (the same PNG files, depth still in millimetres) in TUM layout."""
    (out / "rgb").mkdir(parents=True)
    (out / "depth").mkdir()
    rgb_lines, depth_lines = [], []
    for k, color in enumerate(sorted(frames.glob("frame-*.color.png"))):
        stamp = f"{k / 30.0:.6f}"
        shutil.copy(color, out / "rgb" / f"{stamp}.png")
        shutil.copy(frames / color.name.replace("color", "depth"), out / "depth" / f"{stamp}.png")
        rgb_lines.append(f"{stamp} rgb/{stamp}.png")
        depth_lines.append(f"{stamp} depth/{stamp}.png")
    (out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    return out


# ------------------------------------------------------------------------------------------------
# registry


def test_detect_chooses_the_loader_from_the_input(room, tmp_path):
    assert loaders.detect(room) == "tum"
    frames = to_frames_folder(room, tmp_path / "scene")
    assert loaders.detect(frames) == "frames"
    icl = shutil.copytree(room, tmp_path / "living_room_traj0_frei_png")
    assert loaders.detect(icl) == "icl"
    for name in ("a.bag", "b.db3", "c.mcap"):
        (tmp_path / name).write_bytes(b"")
        assert loaders.detect(tmp_path / name) == "ros"
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="--dataloader"):
        loaders.detect(tmp_path / "notes.txt")
    with pytest.raises(InputError, match="not found"):
        loaders.detect(tmp_path / "missing")
    with pytest.raises(InputError, match="unknown dataloader 'kitti'"):
        loaders.open_sequence(room, "kitti")
    # --dataloader overrides the detection: a frames folder is not a TUM folder.
    with pytest.raises(InputError, match="rgb.txt"):
        loaders.open_sequence(frames, "tum")


# ------------------------------------------------------------------------------------------------
# 7-Scenes / tsdf-fusion


def test_frames_folder_reads_frames_camera_scale_and_poses(room, tmp_path):
    frames = to_frames_folder(room, tmp_path / "scene")
    seq = loaders.open_sequence(frames)
    assert isinstance(seq, FramesFolder) and len(seq) == FRAMES
    np.testing.assert_allclose(seq.timestamps, np.arange(FRAMES) / 30.0)
    assert seq.depth_scale == 1000.0 and not seq.depth_scale_fallback
    assert (seq.camera.fx, seq.camera.cy, seq.camera.width) == (262.5, 119.5, 320)
    assert not seq.camera_fallback and seq.camera_source.endswith("camera-intrinsics.txt")
    rgb, depth = seq.read_frame(4)
    assert np.array_equal(rgb, read_rgb(frames / "frame-000004.color.png"))
    assert np.array_equal(depth, read_depth(frames / "frame-000004.depth.png"))
    gt = load_sequence(room).groundtruth
    np.testing.assert_allclose(seq.groundtruth.poses, gt.poses, atol=1e-12)
    assert loaders.plausible_depth_warning(seq, seq.depth_scale) is None


def test_frames_folder_fallback_camera_jpg_parent_intrinsics_and_invalid_depth(room, tmp_path):
    frames = to_frames_folder(room, tmp_path / "seq-01", intrinsics=False, ext="jpg")
    seq = FramesFolder(frames)
    # 7-Scenes' published intrinsics, scaled from 640x480 to the 320x240 images, as a fallback.
    assert seq.camera_fallback and "7-Scenes" in seq.camera_source
    assert seq.camera.fx == pytest.approx(SEVEN_SCENES_CAMERA.fx / 2)
    assert seq.camera.cx == pytest.approx((320.0 + 0.5) / 2 - 0.5)
    # tsdf-fusion keeps camera-intrinsics.txt in the folder above the frames.
    np.savetxt(tmp_path / "camera-intrinsics.txt", [[250, 0, 160], [0, 251, 120], [0, 0, 1]])
    seq = FramesFolder(frames)
    assert (seq.camera.fx, seq.camera.fy, seq.camera.cx) == (250.0, 251.0, 160.0)
    # 7-Scenes writes 65535 where the sensor saw nothing: read as missing (0).
    d = read_depth(frames / "frame-000002.depth.png")
    d[:5] = 0xFFFF
    save_png(d, frames / "frame-000002.depth.png")
    _, depth = seq.read_frame(2)
    assert np.all(depth[:5] == 0) and np.array_equal(depth[5:], d[5:])


def test_frames_folder_errors_name_the_file(room, tmp_path):
    frames = to_frames_folder(room, tmp_path / "scene")
    big = np.zeros((10, 12), np.uint16)
    save_png(big, frames / "frame-000003.depth.png")
    with pytest.raises(InputError, match=r"image sizes differ: .*frame-000003.color.png is "
                                         r"320x240, .*frame-000003.depth.png is 12x10"):
        FramesFolder(frames).read_frame(3)
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    shutil.copy(frames / "frame-000000.color.png", lonely / "frame-000000.color.png")
    shutil.copy(frames / "frame-000001.depth.png", lonely / "frame-000001.depth.png")
    with pytest.raises(InputError, match=r"lonely: colour and depth have no frames in common"):
        FramesFolder(lonely)
    (frames / "camera-intrinsics.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"camera-intrinsics.txt: expected the 9"):
        FramesFolder(frames)


def _run_json(capsys, *args):
    code = main([str(a) for a in args] + ["--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out.strip().splitlines()[-1]), err


def test_seven_scenes_folder_tracks_exactly_like_the_same_frames_in_tum_layout(
        room, tmp_path, capsys):
    frames = to_frames_folder(room, tmp_path / "scene")
    tum = frames_to_tum(frames, tmp_path / "scene_tum")
    camera = "262.5,262.5,159.5,119.5"
    a, _ = _run_json(capsys, "run", frames, "-o", tmp_path / "frames.txt")
    b, _ = _run_json(capsys, "run", tum, "-o", tmp_path / "tum.txt", "--camera", camera,
                     "--depth-scale", "1000")
    assert a["dataloader"] == "frames" and b["dataloader"] == "tum"
    assert a["frames"] == b["frames"] == FRAMES and a["failures"] == 0
    ta, tb = read_trajectory(tmp_path / "frames.txt"), read_trajectory(tmp_path / "tum.txt")
    np.testing.assert_allclose(ta.timestamps, tb.timestamps, atol=1e-6)
    assert np.array_equal(ta.poses, tb.poses)
    # The frames folder has ground truth (pose.txt): evaluated.
    assert a["ate_rmse_m"] is not None and a["ate_rmse_m"] < 0.01


# ------------------------------------------------------------------------------------------------
# ICL-NUIM


def flipped_icl_copy(room: Path, out: Path) -> Path:
    """``room`` as a camera with negative fy sees it: every image upside down, no camera.txt."""
    shutil.copytree(room, out)
    (out / "camera.txt").unlink()
    for png in list((out / "rgb").glob("*.png")) + list((out / "depth").glob("*.png")):
        with Image.open(png) as img:
            img.load()
            flipped = img.transpose(Image.Transpose.FLIP_TOP_BOTTOM)
        flipped.save(png)
    return out


def test_icl_negative_fy_flips_the_rows_and_recovers_the_true_trajectory(room, tmp_path, capsys):
    icl = flipped_icl_copy(room, tmp_path / "icl_room")
    # fy < 0 with cy = 119.5: rows run against the camera's y axis (ICL-NUIM's convention).
    intrinsics = "262.5,-262.5,159.5,119.5"
    seq = loaders.open_sequence(icl, camera=intrinsics)
    assert isinstance(seq, IclSequence) and seq.flip_rows
    assert (seq.camera.fy, seq.camera.cy) == (262.5, 240 - 1 - 119.5)
    rgb, depth = seq.read_frame(5)
    original = load_sequence(room).read_frame(5)
    assert np.array_equal(rgb, original[0]) and np.array_equal(depth, original[1])

    good, _ = _run_json(capsys, "run", icl, "--camera", intrinsics, "-o", tmp_path / "icl.txt")
    assert good["dataloader"] == "icl" and good["failures"] == 0
    # Taking |fy| without flipping tracks the mirror image: another trajectory.
    mirror, _ = _run_json(capsys, "run", icl, "--dataloader", "tum", "--camera",
                          "262.5,262.5,159.5,119.5", "-o", tmp_path / "mirror.txt")
    # Motion relative to the first frame, compared without any alignment (an alignment could
    # rotate the mirror image of a short, nearly planar path onto the true one).
    gt = load_sequence(room).groundtruth.poses
    truth = np.linalg.inv(gt[0]) @ gt

    def worst(path: Path) -> float:
        est = read_trajectory(path).poses
        rel = np.linalg.inv(est[0]) @ est
        return float(np.max(np.abs(rel[:, :3, :] - truth[:, :3, :])))

    assert worst(tmp_path / "icl.txt") < 5e-3
    assert worst(tmp_path / "mirror.txt") > 5 * worst(tmp_path / "icl.txt")
    assert worst(tmp_path / "mirror.txt") > 2e-2


def test_icl_published_intrinsics_need_640x480(room, tmp_path):
    icl = flipped_icl_copy(room, tmp_path / "lr_kt0")
    with pytest.raises(InputError, match="640x480; give --camera"):
        IclSequence(icl)


# ------------------------------------------------------------------------------------------------
# warnings


def test_fallback_camera_and_depth_scale_warn_in_one_line(room, tmp_path, capsys):
    plain = shutil.copytree(room, tmp_path / "my_sequence")
    (plain / "camera.txt").unlink()
    code = main(["run", str(plain), "--max-frames", "2", "-o", str(tmp_path / "t.txt")])
    err = capsys.readouterr().err
    assert code == 0, err
    lines = [x for x in err.splitlines() if "not read from the data" in x]
    assert len(lines) == 1, err
    assert "preset ros" in lines[0] and "5000" in lines[0]
    assert "--camera" in lines[0] and "--depth-scale" in lines[0]
    # camera.txt present: nothing is guessed, no warning.
    code = main(["run", str(room), "--max-frames", "2", "-o", str(tmp_path / "u.txt")])
    err = capsys.readouterr().err
    assert code == 0 and "warning" not in err, err


def test_implausible_depth_scale_warns_with_the_likely_scale(room, tmp_path):
    seq = load_sequence(room)
    assert loaders.plausible_depth_warning(seq, 5000.0) is None
    warning = loaders.plausible_depth_warning(seq, 100.0)
    assert warning is not None and "try --depth-scale 5000" in warning
    frames = FramesFolder(to_frames_folder(room, tmp_path / "scene"))
    warning = loaders.plausible_depth_warning(frames, 1.0)
    assert warning is not None and "try --depth-scale 1000" in warning


# ------------------------------------------------------------------------------------------------
# ROS bags


def _ros_messages(store, room: Path, colour: str, depth_encoding: str, stamp_offsets=None,
                  depth_rows=None):
    """(topic, msgtype, header stamp, message) for every frame of ``room``."""
    ts = store
    ros1 = "seq" in [f[0] for f in ts.fielddefs["std_msgs/msg/Header"][1]]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    Image_ = ts.types["sensor_msgs/msg/Image"]
    Info = ts.types["sensor_msgs/msg/CameraInfo"]
    Roi = ts.types["sensor_msgs/msg/RegionOfInterest"]

    def header(t: float):
        stamp = Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))
        return Header(seq=0, stamp=stamp, frame_id="cam") if ros1 else Header(
            stamp=stamp, frame_id="cam")

    seq = load_sequence(room)
    fx, fy, cx, cy, w, h = np.loadtxt(room / "camera.txt")
    w, h = int(w), int(h)
    out = []
    for k in range(len(seq)):
        rgb, depth = seq.read_frame(k)
        t = float(seq.timestamps[k])
        td = t + (stamp_offsets[k] if stamp_offsets is not None else 0.0)
        img = rgb[..., ::-1] if colour == "bgr8" else rgb
        out.append(("/camera/rgb/image_color", "sensor_msgs/msg/Image", t, Image_(
            header=header(t), height=h, width=w, encoding=colour, is_bigendian=0, step=3 * w,
            data=np.ascontiguousarray(img).reshape(-1))))
        if depth_encoding == "16UC1":
            d = np.round(depth.astype(np.float64) / 5.0).astype("<u2")
        else:
            d = (depth.astype(np.float64) / 5000.0).astype("<f4")
            d[depth == 0] = np.nan
        if depth_rows is not None:
            d = np.ascontiguousarray(d[:depth_rows])
        out.append(("/camera/depth/image", "sensor_msgs/msg/Image", td, Image_(
            header=header(td), height=d.shape[0], width=w, encoding=depth_encoding, is_bigendian=0,
            step=d.itemsize * w, data=d.view(np.uint8).reshape(-1))))
        if k == 0:
            K = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
            kw = dict(header=header(t), height=h, width=w, distortion_model="plumb_bob",
                      binning_x=0, binning_y=0, roi=Roi(x_offset=0, y_offset=0, height=0,
                                                        width=0, do_rectify=False))
            R = np.eye(3).reshape(-1)
            P = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
            D = np.zeros(5)
            info = Info(**kw, D=D, K=K, R=R, P=P) if ros1 else Info(**kw, d=D, k=K, r=R, p=P)
            out.append(("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo", t, info))
    return out


def write_bag(path: Path, room: Path, version: int, colour="rgb8", depth_encoding="16UC1",
              storage="sqlite3", stamp_offsets=None, log_shuffle=False, skip_topics=(),
              depth_rows=None):
    pytest.importorskip("rosbags", reason="rosbags (extra 'ros') is absent")
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if version == 1 else Stores.ROS2_HUMBLE)
    messages = _ros_messages(store, room, colour, depth_encoding, stamp_offsets, depth_rows)
    messages = [m for m in messages if m[0] not in skip_topics]
    if version == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        serialize = store.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    rng = np.random.default_rng(0)
    with writer:
        conns = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
        for i, (topic, msgtype, t, msg) in enumerate(messages):
            # The log time is when the recorder received a message; with log_shuffle depth
            # arrives up to 50 ms late, so log order differs from header-stamp order.
            late = rng.uniform(0.0, 0.05) if log_shuffle and "depth" in topic else 0.0
            writer.write(conns[topic], int(round((t + 1.0 + late) * 1e9)), serialize(msg, msgtype))
    return path


@pytest.mark.parametrize("version,colour,depth_encoding,storage,suffix", [
    (1, "bgr8", "16UC1", None, ".bag"),
    (2, "rgb8", "32FC1", "sqlite3", ""),
    (2, "rgb8", "16UC1", "mcap", ""),
])
def test_ros_bag_round_trip(room, tmp_path, version, colour, depth_encoding, storage, suffix):
    path = write_bag(tmp_path / f"rec{suffix}", room, version, colour, depth_encoding, storage,
                     log_shuffle=True)
    seq = load_sequence(room)
    # A ROS 2 bag is a folder with metadata.yaml; its storage file can be given alone, too.
    inputs = [path]
    if version == 2:
        inputs += sorted(path.glob("*.db3")) + sorted(path.glob("*.mcap"))
    for given in inputs:
        assert loaders.detect(given) == "ros"
        with loaders.open_sequence(given) as bag:
            assert len(bag) == FRAMES
            np.testing.assert_allclose(bag.timestamps, seq.timestamps, atol=1e-6)
            assert (bag.rgb_topic, bag.depth_topic) == ("/camera/rgb/image_color",
                                                        "/camera/depth/image")
            assert bag.camera.fx == 262.5 and bag.camera.cy == 119.5 and not bag.camera_fallback
            assert bag.camera.distortion is None
            for k in (0, 7, FRAMES - 1):
                rgb, depth = bag.read_frame(k)
                ref_rgb, ref_depth = seq.read_frame(k)
                assert np.array_equal(rgb, ref_rgb)
                if depth_encoding == "16UC1":
                    assert bag.depth_scale == 1000.0 and depth.dtype == np.uint16
                    mm = np.round(ref_depth.astype(np.float64) / 5.0).astype(np.uint16)
                    assert np.array_equal(depth, mm)
                else:
                    assert bag.depth_scale == 1.0 and depth.dtype == np.float32
                    np.testing.assert_allclose(depth, ref_depth / 5000.0, atol=1e-6)
                    assert np.all(depth[ref_depth == 0] == 0)  # NaN read as missing


def test_ros_bag_pairs_by_header_stamp_and_tracks(room, tmp_path, capsys):
    # Depth stamped 5 ms after colour except frame 3, whose depth is 40 ms off (no partner).
    offsets = np.full(FRAMES, 0.005)
    offsets[3] = 0.04
    path = write_bag(tmp_path / "rec.bag", room, 1, stamp_offsets=offsets, log_shuffle=True)
    with loaders.open_sequence(path) as bag:
        assert len(bag) == FRAMES - 1
        np.testing.assert_allclose(bag.depth_stamps - bag.rgb_stamps, 0.005, atol=1e-6)
        assert 3 not in np.round((bag.timestamps - bag.timestamps[0]) * 30).astype(int)
    summary, _ = _run_json(capsys, "run", path, "--max-frames", 6, "-o", tmp_path / "bag.txt")
    assert summary["dataloader"] == "ros" and summary["frames"] == 6
    assert summary["failures"] == 0 and "/camera/rgb/camera_info" in summary["camera_source"]


def test_ros_bag_topics_flags_and_errors(room, tmp_path, capsys):
    path = write_bag(tmp_path / "rec.bag", room, 1)
    with loaders.open_sequence(path, "ros", rgb_topic="/camera/rgb/image_color",
                               depth_topic="/camera/depth/image",
                               info_topic="/camera/rgb/camera_info") as bag:
        assert len(bag) == FRAMES
    with pytest.raises(InputError, match=r"rec.bag: no topic '/nope' \(--rgb-topic\)"):
        loaders.open_sequence(path, rgb_topic="/nope")
    with pytest.raises(InputError, match=r"is a sensor_msgs/msg/CameraInfo, not a"):
        loaders.open_sequence(path, depth_topic="/camera/rgb/camera_info")
    # No stamps within 20 ms: one line naming the bag.
    far = write_bag(tmp_path / "far.bag", room, 1, stamp_offsets=np.full(FRAMES, 100.0))
    code = main(["run", str(far), "-o", str(tmp_path / "x.txt")])
    err = capsys.readouterr().err
    assert code == 1 and len(err.strip().splitlines()) == 1, err
    assert "far.bag: colour and depth have no frames in common" in err
    # Colour and depth of different sizes: one line naming the bag and both topics.
    cropped = write_bag(tmp_path / "cropped.bag", room, 1, depth_rows=200)
    with pytest.raises(InputError, match=r"image sizes differ in .*cropped.bag frame 0: "
                                         r"/camera/rgb/image_color is 320x240, "
                                         r"/camera/depth/image is 320x200"):
        loaders.open_sequence(cropped)
    # No CameraInfo: TUM's default camera, and a warning naming --camera.
    bare = write_bag(tmp_path / "bare.bag", room, 1, skip_topics=("/camera/rgb/camera_info",))
    with loaders.open_sequence(bare) as bag:
        assert bag.camera_fallback and bag.camera.fx == pytest.approx(262.5)
    code = main(["run", str(bare), "--max-frames", "2", "-o", str(tmp_path / "y.txt")])
    err = capsys.readouterr().err
    assert code == 0 and "no CameraInfo" in err and "give --camera" in err, err
    # mono16 depth says nothing of its units: an error unless --depth-scale gives them.
    m16 = write_bag(tmp_path / "m16.bag", room, 1, depth_encoding="16UC1")
    _retag_depth(m16, tmp_path / "mono16.bag")
    with pytest.raises(InputError, match=r"mono16.bag: depth topic /camera/depth/image has "
                                         r"encoding 'mono16'.*--depth-scale"):
        loaders.open_sequence(tmp_path / "mono16.bag")
    with loaders.open_sequence(tmp_path / "mono16.bag", depth_scale=1000.0) as bag:
        assert bag.depth_scale == 1000.0


def _retag_depth(src: Path, dst: Path) -> None:
    """Copy a ROS 1 bag, changing the depth images' encoding to mono16."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([src], default_typestore=store) as reader, Writer(dst) as writer:
        conns = {}
        for c, t, raw in reader.messages():
            msg = reader.deserialize(raw, c.msgtype)
            if c.topic == "/camera/depth/image":
                msg.encoding = "mono16"
            if c.topic not in conns:
                conns[c.topic] = writer.add_connection(c.topic, c.msgtype, typestore=store)
            writer.write(conns[c.topic], t, store.serialize_ros1(msg, c.msgtype))


# ------------------------------------------------------------------------------------------------
# RealSense


def write_realsense(path: Path, room: Path, depth_units: float = 1e-4, depth_half: bool = False):
    """Record ``room``'s frames through a software device (no camera needed). With
    ``depth_half`` the depth stream has half the resolution (so it must be registered)."""
    rs = pytest.importorskip("pyrealsense2", reason="pyrealsense2 (extra 'realsense') is absent")
    seq = load_sequence(room)
    fx, fy, cx, cy, w, h = np.loadtxt(room / "camera.txt")
    w, h = int(w), int(h)
    dev = rs.software_device()
    depth_sensor, colour_sensor = dev.add_sensor("Depth"), dev.add_sensor("Color")

    def stream(kind, uid, bpp, fmt, scale):
        i = rs.intrinsics()
        i.width, i.height = int(w * scale), int(h * scale)
        i.fx, i.fy = fx * scale, fy * scale
        i.ppx, i.ppy = (cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5
        i.model, i.coeffs = rs.distortion.none, [0.0] * 5
        v = rs.video_stream()
        v.type, v.index, v.uid, v.width, v.height = kind, 0, uid, i.width, i.height
        v.fps, v.bpp, v.fmt, v.intrinsics = 30, bpp, fmt, i
        return v

    dscale = 0.5 if depth_half else 1.0
    dp = depth_sensor.add_video_stream(stream(rs.stream.depth, 0, 2, rs.format.z16, dscale))
    cp = colour_sensor.add_video_stream(stream(rs.stream.color, 1, 3, rs.format.rgb8, 1.0))
    depth_sensor.add_read_only_option(rs.option.depth_units, depth_units)
    extrinsics = rs.extrinsics()
    extrinsics.rotation, extrinsics.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    dp.register_extrinsics_to(cp, extrinsics)
    recorder = rs.recorder(str(path), dev)
    depth_sensor.open(dp)
    colour_sensor.open(cp)
    depth_sensor.start(lambda f: None)
    colour_sensor.start(lambda f: None)
    written = {}
    for k in range(len(seq)):
        rgb, depth = seq.read_frame(k)
        metres = depth.astype(np.float64) / 5000.0
        if depth_half:
            # Half-size pixel (u, v) looks along full-size (2u + 0.5, 2v + 0.5): sampling
            # (2u, 2v) is half a full-size pixel off, which the tolerances below allow for.
            metres = metres[::2, ::2]
        raw = np.round(metres / depth_units).astype(np.uint16)
        stamp = 1000.0 * float(seq.timestamps[k])
        written[round(stamp, 3)] = (rgb, raw)
        for sensor, prof, arr, bpp in ((depth_sensor, dp, raw, 2), (colour_sensor, cp, rgb, 3)):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(arr)
            f.bpp, f.stride = bpp, arr.shape[1] * bpp
            f.timestamp, f.domain = stamp, rs.timestamp_domain.hardware_clock
            f.frame_number, f.profile = k, prof.as_video_stream_profile()
            if sensor is depth_sensor:
                f.depth_units = depth_units
            sensor.on_video_frame(f)
    for sensor in (depth_sensor, colour_sensor):
        sensor.stop()
        sensor.close()
    del recorder
    return path, written


def test_realsense_recording_round_trip(room, tmp_path, capsys):
    path, written = write_realsense(tmp_path / "rec.db3", room)
    assert loaders.detect(path) == "realsense"
    with loaders.open_sequence(path) as rec:
        # Frames that the playback delivers come back exactly; not every one need come back.
        assert 2 <= len(rec) <= FRAMES
        assert rec.depth_scale == 10000.0 and "depth units" in rec.depth_scale_source
        assert (rec.camera.fx, rec.camera.cx, rec.camera.width) == (262.5, 159.5, 320)
        for k in range(len(rec)):
            rgb, depth = rec.read_frame(k)
            ref_rgb, ref_raw = written[round(1000.0 * rec.timestamps[k], 3)]
            assert np.array_equal(rgb, ref_rgb) and np.array_equal(depth, ref_raw)
    summary, _ = _run_json(capsys, "run", path, "-o", tmp_path / "rs.txt")
    assert summary["dataloader"] == "realsense" and summary["failures"] == 0


def test_realsense_depth_of_another_resolution_is_registered(room, tmp_path):
    path, written = write_realsense(tmp_path / "half.db3", room, depth_units=1e-3,
                                    depth_half=True)
    with loaders.open_sequence(path, "realsense") as rec:
        assert rec.registered and rec.depth_scale == 1000.0 and len(rec) >= 2
        rgb, depth = rec.read_frame(len(rec) - 1)
        assert depth.shape == rgb.shape[:2] == (240, 320)
        # Every other pixel receives a depth; there it agrees with the full-size depth.
        k = int(np.argmin(np.abs(load_sequence(room).timestamps - rec.timestamps[-1])))
        full = load_sequence(room).read_frame(k)[1].astype(np.float64) / 5.0  # mm
        hit = depth > 0
        assert 0.2 < hit.mean() < 0.3
        assert np.median(np.abs(depth[hit] - full[hit])) < 20.0  # mm


FR1_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "tum_fr1_xyz_first37"


def test_real_tum_frames_as_a_ros_bag_track_like_the_folder(tmp_path, capsys):
    """fr1/xyz written as TUM publishes its bags (32FC1 metres, CameraInfo with the fr1
    calibration and its distortion) tracks like the folder with the fr1 preset."""
    if not FR1_DIR.is_dir():
        pytest.skip(f"real data not found: {FR1_DIR}")
    pytest.importorskip("rosbags", reason="rosbags (extra 'ros') is absent")
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from densevo.io import CAMERA_PRESETS

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    seq = load_sequence(FR1_DIR)
    spec = CAMERA_PRESETS["fr1"]
    frames = 12
    path = tmp_path / "fr1_xyz.bag"

    def header(t):
        sec = int(t)
        return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=int(round((t - sec) * 1e9))), frame_id="openni")

    with Writer(path) as w:
        rgb_c = w.add_connection("/camera/rgb/image_color", "sensor_msgs/msg/Image",
                                 typestore=store)
        depth_c = w.add_connection("/camera/depth/image", "sensor_msgs/msg/Image",
                                   typestore=store)
        info_c = w.add_connection("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo",
                                  typestore=store)
        for k in range(frames):
            rgb, depth = seq.read_frame(k)
            t_rgb, t_depth = float(seq.rgb_stamps[k]), float(seq.depth_stamps[k])
            h, wd = depth.shape
            metres = (depth.astype(np.float32) / np.float32(5000.0)).astype("<f4")
            metres[depth == 0] = np.nan
            img = T["sensor_msgs/msg/Image"]
            w.write(rgb_c, int(t_rgb * 1e9), store.serialize_ros1(img(
                header=header(t_rgb), height=h, width=wd, encoding="rgb8", is_bigendian=0,
                step=3 * wd, data=rgb.reshape(-1)), "sensor_msgs/msg/Image"))
            w.write(depth_c, int(t_depth * 1e9), store.serialize_ros1(img(
                header=header(t_depth), height=h, width=wd, encoding="32FC1", is_bigendian=0,
                step=4 * wd, data=metres.view(np.uint8).reshape(-1)), "sensor_msgs/msg/Image"))
            info = T["sensor_msgs/msg/CameraInfo"](
                header=header(t_rgb), height=h, width=wd, distortion_model="plumb_bob",
                D=np.array(spec.distortion), K=spec.K.reshape(-1), R=np.eye(3).reshape(-1),
                P=np.zeros(12), binning_x=0, binning_y=0,
                roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                          width=0, do_rectify=False))
            w.write(info_c, int(t_rgb * 1e9), store.serialize_ros1(
                info, "sensor_msgs/msg/CameraInfo"))
    with loaders.open_sequence(path) as bag:
        assert bag.camera == spec and bag.depth_scale == 1.0
    a, err = _run_json(capsys, "run", path, "-o", tmp_path / "bag.txt")
    b, _ = _run_json(capsys, "run", FR1_DIR, "--max-frames", frames, "-o", tmp_path / "dir.txt")
    assert "warning" not in err, err
    assert a["frames"] == b["frames"] == frames
    pa = read_trajectory(tmp_path / "bag.txt").poses
    pb = read_trajectory(tmp_path / "dir.txt").poses
    # Float metres against 1/5000 m integers: the same depths up to float rounding.
    assert np.max(np.abs(pa[:, :3, 3] - pb[:, :3, 3])) < 1e-5
