"""Tests of densevo.io: TUM list files, association, sequences, images, cameras, trajectories."""

from __future__ import annotations

import itertools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from densevo.errors import DensevoError, InputError
from densevo.io import (
    CAMERA_PRESETS,
    DEPTH_SCALE,
    CameraSpec,
    Trajectory,
    TrajectoryWriter,
    associate,
    load_sequence,
    parse_camera,
    preset_for_folder,
    quaternion_to_rotation,
    read_camera_file,
    read_depth,
    read_file_list,
    read_frame_pair,
    read_rgb,
    read_trajectory,
    rotation_to_quaternion,
    scale_camera,
    write_camera_file,
    write_trajectory,
)

REPO = Path(__file__).resolve().parents[2]
FR1_DIR = REPO.parent / "shared" / "data" / "tum_fr1_xyz_first37"


@pytest.fixture
def fr1_dir() -> Path:
    if not (FR1_DIR / "rgb.txt").is_file():
        pytest.skip(f"real TUM fr1/xyz chunk not available at {FR1_DIR}")
    return FR1_DIR


@pytest.fixture
def fr1_dir_or_none():
    """The real TUM fr1/xyz chunk when it is beside the repository, else None (no skip)."""
    return FR1_DIR if (FR1_DIR / "rgb.txt").is_file() else None


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniformly distributed rotations from normalised Gaussian quaternions."""
    q = rng.normal(size=(n, 4))
    return quaternion_to_rotation(q / np.linalg.norm(q, axis=1, keepdims=True))


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = random_rotations(rng, n)
    T[:, :3, 3] = rng.normal(scale=3.0, size=(n, 3))
    return T


# --------------------------------------------------------------------------------------------
# errors


def test_input_error_is_a_value_error_and_a_densevo_error():
    err = InputError("x")
    assert isinstance(err, ValueError) and isinstance(err, DensevoError)
    assert not issubclass(DensevoError, ValueError)


# --------------------------------------------------------------------------------------------
# read_file_list


def test_read_file_list_comments_commas_tabs_blank_lines(tmp_path):
    path = write(
        tmp_path / "rgb.txt",
        "# color images\n"
        "# timestamp filename\n"
        "\n"
        "1305031102.175304 rgb/a.png\n"
        "   \n"
        "1305031102.211214,rgb/b.png\n"
        "1305031102.243211\trgb/c.png  extra\n"
        "  # indented comment\n"
        "1305031102.275326, rgb/d.png ,x\n",
    )
    entries = read_file_list(path)
    assert [e[0] for e in entries] == [
        1305031102.175304,
        1305031102.211214,
        1305031102.243211,
        1305031102.275326,
    ]
    assert [e[1] for e in entries] == [
        ["rgb/a.png"],
        ["rgb/b.png"],
        ["rgb/c.png", "extra"],
        ["rgb/d.png", "x"],
    ]


def test_read_file_list_empty_and_comment_only_files(tmp_path):
    assert read_file_list(write(tmp_path / "empty.txt", "")) == []
    assert read_file_list(write(tmp_path / "comments.txt", "# a\n\n# b\n")) == []


@pytest.mark.parametrize(
    "line, expected",
    [
        ("abc rgb/a.png", "timestamp must be a number"),
        ("nan rgb/a.png", "must be finite"),
        ("1305031102.2", "only a timestamp"),
    ],
)
def test_read_file_list_malformed_line_names_file_and_line(tmp_path, line, expected):
    path = write(tmp_path / "depth.txt", "# header\n1.0 depth/a.png\n" + line + "\n")
    with pytest.raises(InputError) as info:
        read_file_list(path)
    assert f"{path}:3" in str(info.value)
    assert expected in str(info.value)


def test_read_file_list_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_file_list(tmp_path / "nope.txt")


# --------------------------------------------------------------------------------------------
# associate


def associate_reference(a, b, max_difference, offset):
    """Direct transcription of the rule of TUM's associate.py: all candidate pairs, sorted by
    (difference, a, b), taken greedily with each stamp used once; result sorted by a."""
    candidates = sorted(
        (abs(ta - (tb + offset)), ta, tb, i, j)
        for (i, ta), (j, tb) in itertools.product(enumerate(a), enumerate(b))
        if abs(ta - (tb + offset)) < max_difference
    )
    used_a, used_b, out = set(), set(), []
    for _, _, _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            out.append((i, j))
    return sorted(out, key=lambda m: (a[m[0]], m[0]))


@pytest.mark.parametrize("seed", range(6))
def test_associate_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_a, n_b = rng.integers(1, 60, size=2)
    # Camera-like stamps at ~30 Hz with jitter, dropped frames, and some exact duplicates of
    # differences so the tie-breaking rule is exercised.
    a = np.sort(rng.uniform(0, 2.0, n_a)).round(3) + 1.3e9
    b = np.sort(rng.uniform(0, 2.0, n_b)).round(3) + 1.3e9
    if seed % 2:
        rng.shuffle(b)  # unsorted input is allowed
    if seed % 3 == 0:
        rng.shuffle(a)
    offset = [0.0, 0.005, -0.01][seed % 3]
    max_difference = [0.02, 0.05, 0.011][seed % 3]
    got = associate(a, b, max_difference=max_difference, offset=offset)
    assert got == associate_reference(a.tolist(), b.tolist(), max_difference, offset)


def test_associate_is_strict_one_to_one_and_greedy():
    # b[0] is nearest to both a's; the closer a (a[1]) gets it, a[0] takes the next best.
    a = [10.000, 10.009]
    b = [10.010, 10.015]
    assert associate(a, b, max_difference=0.02) == [(0, 1), (1, 0)]
    # Equal differences (exact in binary): the smaller stamp of a wins, then the smaller of b,
    # whatever the input order.
    assert associate([0.5, 0.0], [0.25], max_difference=1.0) == [(1, 0)]
    assert associate([0.25], [0.5, 0.0], max_difference=1.0) == [(0, 1)]
    # |dt| == max_difference is not a match (strict '<', as in associate.py).
    assert associate([0.0], [0.5], max_difference=0.5) == []
    assert associate([], [1.0]) == [] and associate([1.0], []) == []


def test_associate_rejects_bad_arguments():
    with pytest.raises(InputError, match="max_difference"):
        associate([1.0], [1.0], max_difference=0.0)
    with pytest.raises(InputError, match="finite"):
        associate([math.nan], [1.0])


# --------------------------------------------------------------------------------------------
# camera presets


def test_camera_presets_hold_the_tum_values():
    fr1 = CAMERA_PRESETS["fr1"]
    assert (fr1.fx, fr1.fy, fr1.cx, fr1.cy) == (517.3, 516.5, 318.6, 255.3)
    assert fr1.distortion == (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)
    fr2 = CAMERA_PRESETS["fr2"]
    assert (fr2.fx, fr2.fy, fr2.cx, fr2.cy) == (520.9, 521.0, 325.1, 249.7)
    assert fr2.distortion == (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)
    fr3 = CAMERA_PRESETS["fr3"]
    assert (fr3.fx, fr3.fy, fr3.cx, fr3.cy, fr3.distortion) == (535.4, 539.2, 320.1, 247.6, None)
    ros = CAMERA_PRESETS["ros"]
    assert (ros.fx, ros.fy, ros.cx, ros.cy, ros.distortion) == (525.0, 525.0, 319.5, 239.5, None)
    assert all((c.width, c.height) == (640, 480) for c in CAMERA_PRESETS.values())
    np.testing.assert_array_equal(ros.K, [[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def test_camera_spec_is_frozen_and_validated():
    cam = CameraSpec(500, 500, 320, 240)
    with pytest.raises(AttributeError):
        cam.fx = 1.0  # type: ignore[misc]
    with pytest.raises(InputError, match="positive"):
        CameraSpec(0.0, 500, 320, 240)
    with pytest.raises(InputError, match="finite"):
        CameraSpec(500, math.inf, 320, 240)
    with pytest.raises(InputError, match="5 coefficients"):
        CameraSpec(500, 500, 320, 240, distortion=(0.1, 0.2))
    with pytest.raises(InputError, match="width"):
        CameraSpec(500, 500, 320, 240, width=0)


@pytest.mark.parametrize(
    "folder, preset",
    [
        ("tum_fr1_xyz_first37", "fr1"),
        ("/data/rgbd_dataset_freiburg1_xyz", "fr1"),
        ("/data/rgbd_dataset_freiburg2_desk/", "fr2"),
        ("FR3_office", "fr3"),
        ("seq-fr2", "fr2"),
        ("fr10_something", "ros"),
        ("africa2", "ros"),
        ("my_sequence", "ros"),
        ("/data/freiburg1_parent/child", "ros"),  # only the folder's own name counts
    ],
)
def test_preset_for_folder(folder, preset):
    assert preset_for_folder(folder) == preset


@pytest.mark.parametrize("name", ["fr1", "fr2", "fr3", "ros"])
def test_parse_camera_presets(name):
    assert parse_camera(name) is CAMERA_PRESETS[name]
    assert parse_camera(f"  {name.upper()} ") is CAMERA_PRESETS[name]


def test_parse_camera_numbers():
    cam = parse_camera("525.0, 525, 319.5,239.5")
    assert cam == CameraSpec(525.0, 525.0, 319.5, 239.5)
    cam9 = parse_camera("517.3,516.5,318.6,255.3,0.2624,-0.9531,-0.0054,0.0026,1.1633")
    assert cam9 == CAMERA_PRESETS["fr1"]


@pytest.mark.parametrize(
    "text",
    [
        "fr4",
        "",
        "525,525,319.5",
        "1,2,3,4,5",
        "a,b,c,d",
        "nan,525,319.5,239.5",
        "525,inf,319.5,239.5",
        "0,525,319.5,239.5",
        "-525,525,319.5,239.5",
        "525,525,319.5,239.5,0,0,0,0,nan",
    ],
)
def test_parse_camera_rejects(text):
    with pytest.raises(InputError, match="camera"):
        parse_camera(text)


# --------------------------------------------------------------------------------------------
# camera.txt


def test_camera_file_round_trip(tmp_path):
    plain = CameraSpec(525.0, 525.0, 319.5, 239.5, 640, 480)
    path = write_camera_file(tmp_path / "camera.txt", plain, comments=["a note"])
    lines = path.read_text().splitlines()
    assert lines == ["# a note", "# fx fy cx cy width height",
                     "525.000000 525.000000 319.500000 239.500000 640 480"]
    assert read_camera_file(path) == plain
    fr1 = CAMERA_PRESETS["fr1"]
    assert read_camera_file(write_camera_file(tmp_path / "fr1.txt", fr1)) == fr1  # distortion


@pytest.mark.parametrize("text", ["", "# only a comment\n", "1 2 3 4 640\n",
                                  "525 525 319.5 239.5 640.5 480\n", "a b c d 640 480\n",
                                  "525 nan 319.5 239.5 640 480\n", "-1 525 319.5 239.5 640 480\n"])
def test_read_camera_file_rejects_with_the_file_named(tmp_path, text):
    path = tmp_path / "camera.txt"
    path.write_text(text)
    with pytest.raises(InputError, match="camera.txt"):
        read_camera_file(path)


def test_scale_camera_keeps_the_image_corner_fixed():
    half = scale_camera(CAMERA_PRESETS["ros"], 320, 240)
    assert (half.width, half.height) == (320, 240)
    assert half.fx == pytest.approx(262.5) and half.cx == pytest.approx(159.5)
    assert half.distortion == CAMERA_PRESETS["ros"].distortion


# --------------------------------------------------------------------------------------------
# images


def test_read_rgb_and_gray_and_depth_round_trip(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "rgb.png"), rgb)

    gray = rng.integers(0, 256, size=(12, 16), dtype=np.uint8)
    Image.fromarray(gray).save(tmp_path / "gray.png")
    out = read_rgb(tmp_path / "gray.png")
    assert out.shape == (12, 16, 3) and out.dtype == np.uint8
    for c in range(3):
        np.testing.assert_array_equal(out[..., c], gray)

    depth = rng.integers(0, 65536, size=(12, 16)).astype(np.uint16)
    depth[0, 0] = 65535
    Image.fromarray(depth).save(tmp_path / "depth.png")
    got = read_depth(tmp_path / "depth.png")
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, depth)

    rgb_pair, depth_pair = read_frame_pair(tmp_path / "rgb.png", tmp_path / "depth.png")
    np.testing.assert_array_equal(rgb_pair, rgb)
    np.testing.assert_array_equal(depth_pair, depth)


def test_read_depth_rejects_8_bit(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((4, 4), 7, dtype=np.uint8)).save(tmp_path / "d8.png")
    with pytest.raises(InputError, match="depth must be 16-bit"):
        read_depth(tmp_path / "d8.png")
    Image.fromarray(np.zeros((4, 4, 3), dtype=np.uint8)).save(tmp_path / "drgb.png")
    with pytest.raises(InputError, match="depth must be 16-bit"):
        read_depth(tmp_path / "drgb.png")


def test_corrupt_missing_and_mismatched_images(tmp_path):
    from PIL import Image

    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    Image.fromarray(np.zeros((40, 50, 3), dtype=np.uint8) + 9).save(tmp_path / "ok.png")
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes((tmp_path / "ok.png").read_bytes()[:60])
    for bad in (garbage, truncated):
        with pytest.raises(InputError) as info:
            read_rgb(bad)
        assert str(bad) in str(info.value)
        with pytest.raises(InputError) as info:
            read_depth(bad)
        assert str(bad) in str(info.value)
    with pytest.raises(InputError, match="not found"):
        read_rgb(tmp_path / "missing.png")

    Image.fromarray(np.zeros((41, 50), dtype=np.uint16)).save(tmp_path / "depth.png")
    with pytest.raises(InputError, match="sizes differ"):
        read_frame_pair(tmp_path / "ok.png", tmp_path / "depth.png")


def _pillow_pixels(path: Path, kind: str):
    """What Pillow alone gives for ``path`` (the reference of the OpenCV path), or the error."""
    from densevo.io import tum

    to_array = tum._rgb_array if kind == "rgb" else tum._depth_array
    try:
        return tum._decode_image(path, lambda img: to_array(path, img))
    except InputError as exc:
        return exc


class _WithoutRgbFlag:
    """cv2 as an OpenCV older than 4.10 shows it: without IMREAD_COLOR_RGB."""

    def __init__(self, cv2):
        self._cv2 = cv2

    def __getattr__(self, name):
        if name == "IMREAD_COLOR_RGB":
            raise AttributeError(name)
        return getattr(self._cv2, name)


@pytest.mark.parametrize("rgb_flag", [True, False], ids=["imread_color_rgb", "bgr_reversed"])
def test_png_decoding_with_opencv_gives_pillows_pixels_and_errors(tmp_path, fr1_dir_or_none,
                                                                   monkeypatch, rgb_flag):
    """read_rgb / read_depth take OpenCV's decoder for plain RGB8 and gray16 PNGs: the arrays
    (values, dtype, shape, order) are Pillow's, and every other file (other layouts, a tRNS
    chunk, truncated, flipped bits) goes to Pillow, with the same result or the same error.
    Both ways to RGB order: decoded so (OpenCV >= 4.10), or BGR reversed."""
    from PIL import Image, PngImagePlugin

    from densevo.io import png_decode

    if not png_decode.opencv_available():
        pytest.skip("OpenCV (cv2) is not installed: images are decoded by Pillow only")
    if not rgb_flag:
        monkeypatch.setattr(png_decode, "_cv2", _WithoutRgbFlag(png_decode._opencv()))
    elif not hasattr(png_decode._opencv(), "IMREAD_COLOR_RGB"):
        pytest.skip("this OpenCV has no IMREAD_COLOR_RGB (older than 4.10)")
    rng = np.random.default_rng(5)
    ramp = np.arange(64, dtype=np.uint8)[None, :, None]
    rgb = (rng.integers(0, 40, size=(48, 64, 3)) + ramp).astype(np.uint8)
    depth = rng.integers(0, 65536, size=(48, 64)).astype(np.uint16)
    gamma = PngImagePlugin.PngInfo()
    gamma.add(b"gAMA", (45455).to_bytes(4, "big"))
    files = {
        "rgb8": (Image.fromarray(rgb), {}, "rgb", True),
        "rgb8_gamma": (Image.fromarray(rgb), {"pnginfo": gamma}, "rgb", True),
        "rgb8_trns": (Image.fromarray(rgb), {"transparency": (1, 2, 3)}, "rgb", False),
        "gray8": (Image.fromarray(rgb[..., 0]), {}, "rgb", False),
        "palette": (Image.fromarray(rgb).convert("P"), {}, "rgb", False),
        "rgba": (Image.fromarray(np.dstack([rgb, rgb[..., :1]])), {}, "rgb", False),
        "depth16": (Image.fromarray(depth), {}, "depth", True),
        "depth16_as_rgb": (Image.fromarray(depth), {}, "rgb", False),
        "rgb8_as_depth": (Image.fromarray(rgb), {}, "depth", False),
    }
    for name, (img, kw, kind, fast) in files.items():
        path = tmp_path / f"{name}.png"
        img.save(path, **kw)
        layout = png_decode.RGB8 if kind == "rgb" else png_decode.GRAY16
        assert (png_decode.read_png(path, layout) is not None) == fast, name
        expected = _pillow_pixels(path, kind)
        reader = read_rgb if kind == "rgb" else read_depth
        if isinstance(expected, InputError):
            with pytest.raises(InputError, match="depth must be 16-bit|expected an 8-bit"):
                reader(path)
            continue
        got = reader(path)
        assert got.dtype == expected.dtype and got.flags.c_contiguous, name
        np.testing.assert_array_equal(got, expected, err_msg=name)
    # Damaged files: a truncated one and bit flips all over it. OpenCV never sees them (their
    # CRC or IEND is wrong), so the outcome is Pillow's, error or pixels.
    data = (tmp_path / "rgb8.png").read_bytes()
    damaged = tmp_path / "damaged.png"
    for k in [len(data) - 1, len(data) // 2] + list(range(8, len(data), 37)):
        for cut in (False, True):
            damaged.write_bytes(data[:k] if cut else
                                data[:k] + bytes([data[k] ^ 0x10]) + data[k + 1:])
            assert png_decode.read_png(damaged, png_decode.RGB8) is None, (k, cut)
            expected = _pillow_pixels(damaged, "rgb")
            if isinstance(expected, InputError):
                with pytest.raises(InputError) as info:
                    read_rgb(damaged)
                assert str(info.value) == str(expected)
            else:
                np.testing.assert_array_equal(read_rgb(damaged), expected)
    # Real TUM frames, when the data is beside the repository.
    if fr1_dir_or_none is not None:
        seq = load_sequence(fr1_dir_or_none)
        for k in (0, len(seq) - 1):
            assert png_decode.read_png(Path(seq.rgb_paths[k]), png_decode.RGB8) is not None
            assert png_decode.read_png(Path(seq.depth_paths[k]), png_decode.GRAY16) is not None
            np.testing.assert_array_equal(read_rgb(seq.rgb_paths[k]),
                                          _pillow_pixels(Path(seq.rgb_paths[k]), "rgb"))
            np.testing.assert_array_equal(read_depth(seq.depth_paths[k]),
                                          _pillow_pixels(Path(seq.depth_paths[k]), "depth"))


# --------------------------------------------------------------------------------------------
# sequences


def test_load_real_fr1_chunk(fr1_dir):
    seq = load_sequence(fr1_dir)
    assert len(seq) == 37
    assert seq.camera_preset == "fr1" and seq.camera is CAMERA_PRESETS["fr1"]
    assert seq.groundtruth is not None and len(seq.groundtruth) == 3000
    assert seq.rgb_stamps[0] == 1305031102.175304 and seq.rgb_stamps[-1] == 1305031103.375327
    assert seq.depth_stamps[0] == 1305031102.160407
    assert np.all(np.abs(seq.rgb_stamps - seq.depth_stamps) < 0.02)
    assert np.all(np.diff(seq.rgb_stamps) > 0)
    assert seq.rgb_paths[0] == (fr1_dir / "rgb" / "1305031102.175304.png").resolve()
    assert all(p.is_file() for p in seq.rgb_paths + seq.depth_paths)

    rgb, depth = seq.read_frame(0)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert depth.shape == (480, 640) and depth.dtype == np.uint16
    valid = depth > 0
    # SOURCE.txt: ~75 % valid pixels; depth of an office scene between 0.3 m and 5 m.
    assert 0.6 < valid.mean() < 0.9
    metres = depth[valid] / DEPTH_SCALE
    assert 0.3 < np.median(metres) < 5.0


def test_load_real_groundtruth_first_pose(fr1_dir):
    gt = read_trajectory(fr1_dir / "groundtruth.txt")
    assert gt.timestamps[0] == 1305031098.6659
    np.testing.assert_array_equal(gt.positions[0], [1.3563, 0.6305, 1.6380])
    q = np.array([0.6132, 0.5962, -0.3311, -0.3986])
    q /= np.linalg.norm(q)
    np.testing.assert_allclose(gt.quaternions[0], -q if q[3] < 0 else q, atol=1e-12)


def test_load_without_associations_file_associates_lists(fr1_dir, tmp_path):
    seq_dir = tmp_path / "rgbd_dataset_freiburg1_xyz"
    seq_dir.mkdir()
    for name in ("rgb.txt", "depth.txt"):
        shutil.copy(fr1_dir / name, seq_dir / name)
    for name in ("rgb", "depth"):
        (seq_dir / name).symlink_to(fr1_dir / name, target_is_directory=True)
    seq = load_sequence(seq_dir)
    rgb_list = read_file_list(seq_dir / "rgb.txt")
    depth_list = read_file_list(seq_dir / "depth.txt")
    expected = associate_reference([e[0] for e in rgb_list], [e[0] for e in depth_list], 0.02, 0.0)
    assert len(seq) == len(expected) > 0
    np.testing.assert_array_equal(seq.rgb_stamps, [rgb_list[i][0] for i, _ in expected])
    np.testing.assert_array_equal(seq.depth_stamps, [depth_list[j][0] for _, j in expected])
    assert len(set(seq.depth_paths)) == len(seq)  # one-to-one, unlike the shipped associations
    assert seq.groundtruth is None and seq.camera_preset == "fr1"


def _mini_sequence(folder: Path, rgb_stamps, depth_stamps) -> Path:
    from PIL import Image

    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rgb_lines, depth_lines = ["# color images"], ["# depth maps"]
    for t in rgb_stamps:
        Image.fromarray(np.zeros((6, 8, 3), dtype=np.uint8)).save(folder / "rgb" / f"{t:.6f}.png")
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
    for t in depth_stamps:
        Image.fromarray(np.full((6, 8), 5000, dtype=np.uint16)).save(
            folder / "depth" / f"{t:.6f}.png"
        )
        depth_lines.append(f"{t:.6f} depth/{t:.6f}.png")
    write(folder / "rgb.txt", "\n".join(rgb_lines) + "\n")
    write(folder / "depth.txt", "\n".join(depth_lines) + "\n")
    return folder


def test_load_sequence_small_folder_with_groundtruth(tmp_path):
    folder = _mini_sequence(tmp_path / "seq", [1.0, 1.1, 1.2], [1.005, 1.095, 1.3])
    write(
        folder / "groundtruth.txt",
        "# t tx ty tz qx qy qz qw\n1.0 0 0 0 0 0 0 1\n1.1 0.1 0 0 0 0 0 2\n",
    )
    seq = load_sequence(folder)
    np.testing.assert_array_equal(seq.rgb_stamps, [1.0, 1.1])
    np.testing.assert_array_equal(seq.depth_stamps, [1.005, 1.095])
    assert seq.camera_preset == "ros"
    assert len(seq.groundtruth) == 2
    rgb, depth = seq.read_frame(1)
    assert rgb.shape == (6, 8, 3) and depth[0, 0] == 5000


def test_load_sequence_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_sequence(tmp_path / "missing")
    write(tmp_path / "file.txt", "x")
    with pytest.raises(InputError, match="not a folder"):
        load_sequence(tmp_path / "file.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty"):
        load_sequence(tmp_path / "empty")

    only_rgb = tmp_path / "only_rgb"
    only_rgb.mkdir()
    write(only_rgb / "rgb.txt", "1.0 rgb/a.png\n")
    with pytest.raises(InputError, match="no depth.txt"):
        load_sequence(only_rgb)

    apart = _mini_sequence(tmp_path / "apart", [1.0, 2.0], [1.5, 2.5])
    with pytest.raises(InputError, match="no colour/depth pairs"):
        load_sequence(apart)

    missing = _mini_sequence(tmp_path / "missing_img", [1.0, 2.0], [1.0, 2.0])
    (missing / "depth" / "2.000000.png").unlink()
    with pytest.raises(InputError, match=r"does not exist: .*2\.000000\.png"):
        load_sequence(missing)

    bad_assoc = _mini_sequence(tmp_path / "bad_assoc", [1.0], [1.0])
    write(bad_assoc / "associations.txt", "# c\n1.0 rgb/1.000000.png 1.0\n")
    with pytest.raises(InputError, match=r"associations\.txt:2: expected 4 fields"):
        load_sequence(bad_assoc)
    write(bad_assoc / "associations.txt", "1.0 rgb/1.000000.png x depth/1.000000.png\n")
    with pytest.raises(InputError, match=r"associations\.txt:1: depth timestamp must be a number"):
        load_sequence(bad_assoc)
    write(bad_assoc / "associations.txt", "# nothing\n")
    with pytest.raises(InputError, match="no colour/depth pairs"):
        load_sequence(bad_assoc)


# --------------------------------------------------------------------------------------------
# quaternions


def hard_rotations() -> np.ndarray:
    """Identity, tiny angles, and rotations at and near 180 degrees about several axes."""
    axes = [
        np.array(a, dtype=float)
        for a in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3], [-1, -1, -1])
    ]
    angles = [0.0, 1e-12, 1e-6, 0.5, math.pi / 2, math.pi - 1e-4, math.pi - 1e-9, math.pi]
    mats = []
    for axis, angle in itertools.product(axes, angles):
        axis = axis / np.linalg.norm(axis)
        q = np.concatenate([math.sin(angle / 2) * axis, [math.cos(angle / 2)]])
        mats.append(quaternion_to_rotation(q))
    return np.array(mats)


def test_quaternion_to_rotation_matches_scipy():
    Rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4)) * rng.uniform(0.1, 10.0, size=(200, 1))  # not normalised
    np.testing.assert_allclose(
        quaternion_to_rotation(q), Rotation.from_quat(q).as_matrix(), atol=1e-14
    )
    # Single quaternion, q and -q equal.
    np.testing.assert_allclose(
        quaternion_to_rotation(q[0]), quaternion_to_rotation(-q[0]), atol=1e-15
    )


def test_rotation_to_quaternion_matches_scipy_including_near_180_degrees():
    Rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    R = np.concatenate([hard_rotations(), Rotation.random(300, random_state=5).as_matrix()])
    q = rotation_to_quaternion(R)
    q_ref = Rotation.from_matrix(R).as_quat()
    # A quaternion is defined up to sign; ours has w >= 0.
    sign = np.where(np.sum(q * q_ref, axis=1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q, sign * q_ref, atol=1e-12)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-14)
    # Exactly 180 degrees about z: w = 0, and the matrix is reproduced exactly.
    Rz = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(np.abs(rotation_to_quaternion(Rz)), [0, 0, 1, 0], atol=1e-16)


def test_quaternion_rejects_zero_and_bad_shapes():
    with pytest.raises(InputError, match="non-zero"):
        quaternion_to_rotation([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="shape"):
        quaternion_to_rotation([1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="shape"):
        rotation_to_quaternion(np.eye(4))


# --------------------------------------------------------------------------------------------
# trajectories


def test_trajectory_validation_and_accessors():
    rng = np.random.default_rng(6)
    T = random_poses(rng, 5)
    traj = Trajectory(np.arange(5.0), T)
    assert len(traj) == 5
    np.testing.assert_array_equal(traj.positions, T[:, :3, 3])
    assert len(traj.subset([0, 2])) == 2
    with pytest.raises(InputError, match=r"\(N, 4, 4\)"):
        Trajectory(np.arange(5.0), T[:, :3, :])
    with pytest.raises(InputError, match="5 timestamps but 4 poses"):
        Trajectory(np.arange(5.0), T[:4])
    T[1, 0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        Trajectory(np.arange(5.0), T)


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(7)
    n = 50
    stamps = 1305031102.175304 + np.cumsum(rng.uniform(0.02, 0.04, n))
    T = random_poses(rng, n)
    T[0, :3, :3] = np.diag([-1.0, 1.0, -1.0])  # exactly 180 degrees
    traj = Trajectory(stamps, T)
    path = tmp_path / "traj.txt"
    write_trajectory(path, traj)
    back = read_trajectory(path)
    np.testing.assert_array_equal(back.timestamps, stamps)  # stamps survive bit-exactly
    np.testing.assert_allclose(back.poses, T, atol=1e-9, rtol=0)
    first = path.read_text().splitlines()
    assert first[0].startswith("#") and len(first[1].split()) == 8


def test_read_trajectory_tolerant_format_and_normalisation(tmp_path):
    path = write(
        tmp_path / "gt.txt",
        "# ground truth\n\n1.5, 1, 2, 3, 0, 0, 0, 2\n2.5\t1 2 3 0 0 3 4\n",
    )
    traj = read_trajectory(path)
    np.testing.assert_array_equal(traj.timestamps, [1.5, 2.5])
    np.testing.assert_allclose(
        traj.poses[0],
        np.diag([1.0, 1, 1, 1])
        + np.array([[0, 0, 0, 1], [0, 0, 0, 2], [0, 0, 0, 3], [0, 0, 0, 0]]),
        atol=1e-15,
    )
    np.testing.assert_allclose(traj.quaternions[1], [0, 0, 0.6, 0.8], atol=1e-15)


@pytest.mark.parametrize(
    "line, expected",
    [
        ("1.0 1 2 3 0 0 0", "expected 8 fields"),
        ("1.0 1 2 3 0 0 0 1 9", "expected 8 fields"),
        ("1.0 1 2 x 0 0 0 1", "tz must be a number"),
        ("1.0 1 2 3 0 0 0 inf", "qw must be finite"),
        ("1.0 1 2 3 0 0 0 0", "quaternion (qx qy qz qw) must be non-zero"),
    ],
)
def test_read_trajectory_malformed_lines(tmp_path, line, expected):
    path = write(tmp_path / "t.txt", "0.5 0 0 0 0 0 0 1\n# c\n" + line + "\n")
    with pytest.raises(InputError) as info:
        read_trajectory(path)
    assert f"{path}:3" in str(info.value) and expected in str(info.value)


def test_read_trajectory_empty(tmp_path):
    path = write(tmp_path / "t.txt", "# only a header\n")
    with pytest.raises(InputError, match="no poses"):
        read_trajectory(path)
    assert len(read_trajectory(path, allow_empty=True)) == 0


def test_trajectory_writer_leaves_valid_partial_file(tmp_path):
    rng = np.random.default_rng(8)
    T = random_poses(rng, 4)
    path = tmp_path / "live.txt"
    with pytest.raises(RuntimeError):
        with TrajectoryWriter(path) as writer:
            for k in range(3):
                writer.write(10.0 + k, T[k])
                # Every written pose is on disk at once, readable while the writer is open.
                partial = read_trajectory(path)
                assert len(partial) == k + 1
                np.testing.assert_allclose(partial.poses[k], T[k], atol=1e-12)
            raise RuntimeError("interrupted run")
    assert writer.count == 3
    final = read_trajectory(path)
    np.testing.assert_array_equal(final.timestamps, [10.0, 11.0, 12.0])
    with pytest.raises(InputError, match="closed"):
        writer.write(13.0, T[3])


def test_trajectory_writer_rejects_non_rigid_pose(tmp_path):
    with TrajectoryWriter(tmp_path / "t.txt") as writer:
        bad = np.eye(4)
        bad[0, 0] = 1.01
        with pytest.raises(InputError, match="not a rotation"):
            writer.write(1.0, bad)
        with pytest.raises(InputError, match="4x4"):
            writer.write(1.0, np.eye(3))
    assert len(read_trajectory(tmp_path / "t.txt", allow_empty=True)) == 0
