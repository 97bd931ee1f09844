"""Property-based fuzzing of densevo's parsers (hypothesis).

Every parser of user files and arguments -- TUM list files, association and trajectory files,
whole sequence folders, the camera argument and ``camera.txt``, TOML/JSON configs and option
mappings, the per-frame sidecar that ``--resume`` reads -- gets mutated versions of real files
(the TUM fr1/xyz chunk in /work/shared/data, when present, and small built-in samples) and text
made from scratch. The guarantee under test (docs/errors.md): a parser either returns a valid
result or raises :class:`densevo.errors.InputError` (a ``DensevoError`` and a ``ValueError``)
naming the problem; no other exception ever escapes. What it returns is checked too.

By default each test runs a fixed, reproducible set of examples (``derandomize``). Set
``DENSEVO_FUZZ_EXAMPLES=N`` for more examples per test and ``DENSEVO_FUZZ_RANDOM=1`` for new
random ones on every run (the long fuzzing run of docs/errors.md).

The C++ alignment is fuzzed separately, under AddressSanitizer and UBSan, by cpp/fuzz
(scripts/sanitize.sh).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from densevo.errors import DensevoError, InputError
from densevo.io import (
    CameraSpec,
    load_sequence,
    parse_camera,
    read_camera_file,
    read_config,
    read_file_list,
    read_trajectory,
    write_trajectory,
)
from densevo.io.resume import COLUMNS, MAGIC, format_row, read_frames
from densevo.odometry import FrameResult
from densevo.options import OdometryOptions, align_options_from_dict, build_options

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation

FR1_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "tum_fr1_xyz_first37"

# Hypothesis keeps caches in ./.hypothesis even without an example database; keep the source
# tree clean unless a storage directory is configured.
if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "densevo-hypothesis")

FUZZ = settings(
    max_examples=int(os.environ.get("DENSEVO_FUZZ_EXAMPLES", "150")),
    deadline=None,
    database=None,  # nothing written into the source tree
    derandomize=os.environ.get("DENSEVO_FUZZ_RANDOM", "") != "1",
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def test_input_error_is_the_documented_type():
    assert issubclass(InputError, DensevoError) and issubclass(InputError, ValueError)


# ------------------------------------------------------------------------------------------------
# seeds


def _real(name: str, lines: int):
    """The first ``lines`` lines of a real TUM file (enough to keep each example fast), or None."""
    path = FR1_DIR / name
    if not path.is_file():
        return None
    with open(path, encoding="utf-8") as f:
        return "".join(line for _, line in zip(range(lines), f))


def _seeds(*texts):
    return [t for t in texts if t is not None]


LIST_SEEDS = _seeds(
    "# color images\n# timestamp filename\n1305031102.175304 rgb/1305031102.175304.png\n"
    "1305031102.211214\trgb/1305031102.211214.png\n\n1305031102.243211,rgb/x.png\n",
    _real("rgb.txt", 20), _real("depth.txt", 20), _real("associations.txt", 20),
    _real("accelerometer.txt", 20),
)
ASSOC_SEEDS = _seeds(
    "1000.000000 rgb/0.png 1000.000000 depth/0.png\n1000.033333 rgb/1.png 1000.033333 depth/1.png\n",
    _real("associations.txt", 38),
)
TRAJ_SEEDS = _seeds(
    "# timestamp tx ty tz qx qy qz qw\n1000.0 0 0 0 0 0 0 1\n1000.5 0.1 -0.2 1.5 0.5 0.5 -0.5 0.5\n"
    "1001.0,1,2,3,1e-3,0,0,2\n",
    _real("groundtruth.txt", 40),
)
CAMERA_ARG_SEEDS = ["fr1", "FR3", " ros ", "525,525,319.5,239.5", "525, 525, 319.5, 239.5",
                    "517.3,516.5,318.6,255.3,0.2624,-0.9531,-0.0054,0.0026,1.1633"]
CAMERA_FILE_SEEDS = [
    "# fx fy cx cy width height\n525.0 525.0 319.5 239.5 640 480\n",
    "262.5 262.5 159.5 119.5 320 240 0.1 -0.2 0.001 0.002 0.05\n",
    "# comment only\n\n  517.3, 516.5, 318.6, 255.3, 640, 480\n",
]
TOML_SEEDS = [
    'mode = "keyframe"\nuse_prior = true\nprior_information = [1e8, 1e8, 1e8, 1e8, 1e8, 1e8]\n\n'
    '[align]\nlevels = 5\nweight = "huber"\nweight_param = 0.05\n',
    '[odometry]\nkeyframe_max_translation = 0.1\nmin_depth = 0.2\nmax_depth = 8\n'
    '[align]\nsolver = "lm"\nmax_iterations_per_level = [5, 10, 20]\nthreads = 2\n',
    "levels = 3\nfinest_level = 1\ngeometric_weight = 0.5\nmin_valid_depth = 0.02\n",
]
JSON_SEEDS = [
    '{"mode": "frame", "align": {"weight": "cauchy", "weight_param": 2.3849}}',
    '{"use_prior": true, "prior_information": [[1e6,0,0,0,0,0],[0,1e6,0,0,0,0],[0,0,1e6,0,0,0],'
    '[0,0,0,1e6,0,0],[0,0,0,0,1e6,0],[0,0,0,0,0,1e6]], "min_depth_agreement": 0.4}',
]


def _sidecar_seed() -> str:
    settings_json = json.dumps({"sequence": "/data/seq", "camera": [525.0, 525.0, 319.5, 239.5,
                                                                    640, 480, None]})
    rows = []
    for i in range(3):
        T = np.eye(4)
        T[:3, 3] = (0.01 * i, 0.0, -0.02 * i)
        rows.append(format_row(FrameResult(
            index=i, timestamp=1000.0 + i / 30, T_world_cam=T, T_cur_ref=np.eye(4),
            covariance=np.eye(6) * (1e-6 if i else 0.0), status="first" if i == 0 else "converged",
            ok=True, iterations=3 * i, keyframe=True, ms=1.5, reference_index=i - 1)))
    return MAGIC + settings_json + "\n" + ",".join(COLUMNS) + "\n" + "".join(rows)


SIDECAR_SEEDS = [_sidecar_seed()]


# ------------------------------------------------------------------------------------------------
# mutations

# Tokens that parsers get wrong: special floats, exotic digits and separators, line breaks that
# str.splitlines() knows but editors do not, a byte-order mark, NUL, quotes and brackets.
TOKENS = [
    "nan", "NaN", "-nan", "inf", "-Infinity", "1e400", "-1e400", "1e-400", "-0", "0", "0.0",
    "1e308", "4.9e-324", "0x10", "1_000", "\u0661\u0662", "\uff11\uff12", "1.5.2", "--1", "+",
    "-", ".", "e", "E5", "", "#", ",", ",,", "\t", "  ", "\r", "\r\n", "\n", "\x00", "\x0b",
    "\x0c", "\x1c", "\x85", "\u2028", "\u00a0", "\ufeff", "\u00e9", "\U0001f600", "\ud800", '"',
    "'", "[", "]", "{", "}", "=", "[align]", "true", "1" * 400, "9" * 30, "rgb/x.png",
    "../../etc/passwd", "a" * 300,
]
token = st.one_of(
    st.sampled_from(TOKENS),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10 ** 25), max_value=10 ** 25).map(str),
    st.text(max_size=8),
)
edit = st.one_of(
    st.tuples(st.just("insert"), st.floats(0, 1), token),
    st.tuples(st.just("delete"), st.floats(0, 1), st.integers(1, 40)),
    st.tuples(st.just("replace_token"), st.floats(0, 1), token),
    st.tuples(st.just("duplicate_line"), st.floats(0, 1), st.none()),
    st.tuples(st.just("drop_line"), st.floats(0, 1), st.none()),
    st.tuples(st.just("swap_lines"), st.floats(0, 1), st.floats(0, 1)),
    st.tuples(st.just("truncate"), st.floats(0, 1), st.none()),
)


def _at(fraction: float, n: int) -> int:
    return min(n, int(fraction * (n + 1)))


def apply_edit(text: str, e) -> str:
    kind, where, arg = e
    if kind == "insert":
        i = _at(where, len(text))
        return text[:i] + arg + text[i:]
    if kind == "delete":
        i = _at(where, len(text))
        return text[:i] + text[i + arg:]
    if kind == "truncate":
        return text[: _at(where, len(text))]
    lines = text.split("\n")
    if kind == "replace_token":
        tokens = text.replace(",", " ").replace("\t", " ").split(" ")
        if not tokens:
            return arg
        target = tokens[min(len(tokens) - 1, int(where * len(tokens)))]
        return text.replace(target, arg, 1) if target else text + arg
    i = min(len(lines) - 1, int(where * len(lines)))
    if kind == "duplicate_line":
        lines.insert(i, lines[i])
    elif kind == "drop_line":
        del lines[i]
    elif kind == "swap_lines":
        j = min(len(lines) - 1, int(arg * len(lines)))
        lines[i], lines[j] = lines[j], lines[i]
    return "\n".join(lines)


@st.composite
def mutated_text(draw, seeds):
    """A seed with a few random edits (str; may hold lone surrogates)."""
    text = draw(st.sampled_from(seeds))
    for e in draw(st.lists(edit, max_size=6)):
        text = apply_edit(text, e)
    return text


@st.composite
def scratch_lines(draw):
    """Text built from scratch: lines of tokens and numbers."""
    line = st.lists(token, max_size=10).map(lambda ts: " ".join(ts))
    return "\n".join(draw(st.lists(line, max_size=8)))


@st.composite
def file_bytes(draw, seeds):
    """File content: a mutated seed or scratch text, encoded (lone surrogates become invalid
    UTF-8), sometimes with a few bytes overwritten."""
    text = draw(st.one_of(mutated_text(seeds), scratch_lines()))
    data = bytearray(text.encode("utf-8", "surrogatepass"))
    for where, value in draw(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)),
                                      max_size=2)):
        if data:
            data[min(len(data) - 1, int(where * len(data)))] = value
    return bytes(data)


def decoded(data: bytes):
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def data_lines(text: str):
    """The fields of the lines a TUM-style parser must read: not a comment, not blank (a line
    of separators only counts as blank)."""
    out = []
    for raw in text.splitlines():
        line = raw.strip()
        if line and not line.startswith("#") and line.replace(",", " ").split():
            out.append(line.replace(",", " ").split())
    return out


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def write(folder: Path, name: str, data: bytes) -> Path:
    path = folder / name
    path.write_bytes(data)
    return path


# ------------------------------------------------------------------------------------------------
# TUM list, association and trajectory files


@FUZZ
@given(data=file_bytes(LIST_SEEDS))
@example(data=b"\xff\xfe1305031102.175304 rgb/x.png\n")
@example(data="1305031102.175304\u2028rgb/x.png\n".encode())
@example(data=b"1305031102.175304 rgb/x.png\n,\n ,, \n")
def test_list_file_parser(workdir, data):
    path = write(workdir, "rgb.txt", data)
    try:
        entries = read_file_list(path)
    except InputError:
        return
    text = decoded(data)
    assert text is not None, "a file that is not UTF-8 must be rejected"
    lines = data_lines(text)
    assert len(entries) == len(lines)
    for (stamp, fields), tokens in zip(entries, lines):
        assert math.isfinite(stamp) and stamp == float(tokens[0])
        assert fields == tokens[1:] and len(fields) >= 1


def expected_rotation(q) -> np.ndarray:
    """Rotation of a quaternion (x, y, z, w) of any non-zero scale: scaled by its largest
    component first, so that no intermediate value overflows or underflows."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.max(np.abs(q))
    return Rotation.from_quat(q).as_matrix()


@FUZZ
@given(data=file_bytes(TRAJ_SEEDS), allow_empty=st.booleans())
@example(data=b"1000.0 0 0 0 1e200 0 0 0\n", allow_empty=False)
@example(data=b"1000.0 0 0 0 1e-170 1e-170 0 1e-170\n", allow_empty=False)
@example(data=b"1000.0 1e308 -1e308 0 0 0 0 1\n", allow_empty=False)
def test_trajectory_parser_and_round_trip(workdir, data, allow_empty):
    path = write(workdir, "traj.txt", data)
    try:
        traj = read_trajectory(path, allow_empty=allow_empty)
    except InputError:
        return
    text = decoded(data)
    assert text is not None
    lines = data_lines(text)
    assert len(traj) == len(lines) and (allow_empty or len(traj) > 0)
    for T, t, tokens in zip(traj.poses, traj.timestamps, lines):
        values = [float(x) for x in tokens]
        assert t == values[0]
        np.testing.assert_array_equal(T[:3, 3], values[1:4])
        np.testing.assert_allclose(T[:3, :3], expected_rotation(values[4:]), atol=1e-9)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # Whatever was read can be written and read back unchanged.
    out = workdir / "round_trip.txt"
    write_trajectory(out, traj)
    again = read_trajectory(out, allow_empty=True)
    np.testing.assert_array_equal(again.timestamps, traj.timestamps)
    np.testing.assert_array_equal(again.positions, traj.positions)
    np.testing.assert_allclose(again.rotations, traj.rotations, atol=1e-12)


@pytest.fixture(scope="module")
def sequence_dir(workdir) -> Path:
    """A folder whose images exist (as empty files) for every name in the seeds."""
    folder = workdir / "sequence"
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    for text in ASSOC_SEEDS + LIST_SEEDS:
        for tokens in data_lines(text):
            for tok in tokens[1:]:
                if tok.endswith(".png") and "/" in tok and ".." not in tok:
                    (folder / tok).parent.mkdir(parents=True, exist_ok=True)
                    (folder / tok).touch()
    return folder


@FUZZ
@given(
    layout=st.sampled_from(["associations", "lists"]),
    first=file_bytes(ASSOC_SEEDS + LIST_SEEDS),
    second=file_bytes(LIST_SEEDS),
    groundtruth=st.one_of(st.none(), file_bytes(TRAJ_SEEDS)),
)
@example(layout="associations", first=b"1000 rgb/\x00.png 1000 depth/0.png\n", second=b"",
         groundtruth=None)
@example(layout="associations", first=("1000 " + "a" * 300 + ".png 1000 b.png\n").encode(),
         second=b"", groundtruth=None)
def test_sequence_folder_loader(sequence_dir, layout, first, second, groundtruth):
    for name in ("associations.txt", "rgb.txt", "depth.txt", "groundtruth.txt"):
        (sequence_dir / name).unlink(missing_ok=True)
    if layout == "associations":
        write(sequence_dir, "associations.txt", first)
    else:
        write(sequence_dir, "rgb.txt", first)
        write(sequence_dir, "depth.txt", second)
    if groundtruth is not None:
        write(sequence_dir, "groundtruth.txt", groundtruth)
    try:
        seq = load_sequence(sequence_dir)
    except InputError:
        return
    assert len(seq) > 0 and len(seq.rgb_paths) == len(seq.depth_paths) == len(seq.depth_stamps)
    assert np.all(np.isfinite(seq.rgb_stamps)) and np.all(np.isfinite(seq.depth_stamps))
    assert all(p.is_file() for p in seq.rgb_paths + seq.depth_paths)


def test_real_files_parse():
    if not FR1_DIR.is_dir():
        pytest.skip(f"real TUM data not found at {FR1_DIR}")
    seq = load_sequence(FR1_DIR)
    assert len(seq) == 37 and len(seq.groundtruth) == 3000
    assert len(read_file_list(FR1_DIR / "accelerometer.txt")) > 15000


# ------------------------------------------------------------------------------------------------
# cameras


@FUZZ
@given(text=st.one_of(mutated_text(CAMERA_ARG_SEEDS), scratch_lines(), st.text(max_size=40)))
def test_camera_argument_parser(text):
    try:
        spec = parse_camera(text)
    except InputError:
        return
    assert isinstance(spec, CameraSpec)
    assert spec.fx > 0 and spec.fy > 0 and math.isfinite(spec.cx) and math.isfinite(spec.cy)
    assert spec.distortion is None or (len(spec.distortion) == 5
                                       and all(math.isfinite(c) for c in spec.distortion))


@FUZZ
@given(data=file_bytes(CAMERA_FILE_SEEDS))
@example(data=b"525 525 319.5 239.5 1e300 480\n")
@example(data=b"525 525 319.5 239.5 640.5 480\n")
def test_camera_file_parser(workdir, data):
    path = write(workdir, "camera.txt", data)
    try:
        spec = read_camera_file(path)
    except InputError:
        return
    assert spec.fx > 0 and spec.fy > 0 and spec.width > 0 and spec.height > 0
    assert isinstance(spec.width, int) and isinstance(spec.height, int)


# ------------------------------------------------------------------------------------------------
# configs and option mappings


def check_options(options: OdometryOptions):
    options.validate()
    plain = options.to_dict()
    json.dumps(plain, allow_nan=False)
    # What a config produced can be written out and read back as the same options.
    assert OdometryOptions.from_dict(plain).to_dict() == plain


@FUZZ
@given(data=st.one_of(file_bytes(TOML_SEEDS).map(lambda d: (".toml", d)),
                      file_bytes(JSON_SEEDS).map(lambda d: (".json", d))))
@example(data=(".json", b"[" * 100_000))
@example(data=(".json", b'{"levels": ' + b"9" * 400 + b"}"))
@example(data=(".json", b'{"keyframe_max_translation": ' + b"1" * 400 + b"}"))
@example(data=(".json", b'{"levels": ' + b"1" * 5000 + b"}"))
@example(data=(".toml", b"levels = " + b"1" * 5000))
@example(data=(".toml", b"prior_information = " + b"[" * 5000 + b"]" * 5000))
@example(data=(".toml", b"min_depth = 1" + b"0" * 400))
def test_config_files(workdir, data):
    suffix, content = data
    path = write(workdir, "config" + suffix, content)
    try:
        options = build_options(read_config(path), source=f"config {path}")
    except InputError:
        return
    check_options(options)


json_value = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-(10 ** 400), 10 ** 400),
              st.floats(), st.text(max_size=10)),
    lambda inner: st.one_of(st.lists(inner, max_size=7),
                            st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=40,
)
option_names = st.sampled_from(
    list(OdometryOptions.field_names()) + list(OdometryOptions().to_dict()["align"])
    + ["align", "odometry", "bogus", ""]
)
plausible_value = st.one_of(
    json_value, st.sampled_from(["frame", "keyframe", "gn", "lm", "huber", "student_t", "mad"]),
    st.lists(st.floats(-1e9, 1e9), min_size=6, max_size=6),
)
option_mapping = st.dictionaries(
    option_names,
    st.one_of(plausible_value, st.dictionaries(option_names, plausible_value, max_size=4)),
    max_size=6,
)


@FUZZ
@given(values=option_mapping)
@example(values={"prior_information": [10 ** 400] * 6})
@example(values={"min_depth": 10 ** 400})
@example(values={"align": {"levels": 2 ** 70}})
def test_option_mappings(values):
    try:
        options = OdometryOptions.from_dict(values)
    except InputError:
        return
    check_options(options)


@FUZZ
@given(values=st.dictionaries(option_names, plausible_value, max_size=6))
def test_alignment_option_mappings(values):
    try:
        options = align_options_from_dict(values)
    except InputError:
        return
    options.validate()


# ------------------------------------------------------------------------------------------------
# the per-frame sidecar (read by --resume)


@FUZZ
@given(data=file_bytes(SIDECAR_SEEDS))
@example(data=(MAGIC + "[" * 100_000 + "\n").encode())
def test_sidecar_parser(workdir, data):
    path = write(workdir, "traj.txt.frames.csv", data)
    try:
        settings_obj, rows = read_frames(path)
    except InputError:
        return
    indices = [r.index for r in rows]
    assert indices == sorted(set(indices))
    for r in rows:
        assert np.all(np.isfinite(r.T_world_cam)) and math.isfinite(r.timestamp)
        assert r.covariance.shape == (6, 6) and np.array_equal(r.covariance, r.covariance.T)
