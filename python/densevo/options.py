"""Options of the odometry and their (de)serialisation: :class:`OdometryOptions` and plain
mappings of :class:`densevo.AlignOptions` (config files, JSON summaries, resume files).

Mappings are order-free: a robust weight function and its parameter (``weight`` and
``weight_param``, ``depth_weight`` and ``depth_weight_param``) may come in any order, in a
file as in keyword arguments; the parameter always refers to the function given with it.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

from ._core import AlignOptions
from .errors import InputError
from .io.tum import DEPTH_SCALE

__all__ = [
    "ALIGN_FIELDS",
    "DEFAULT_PRIOR_INFORMATION",
    "MODES",
    "WEIGHT_FIELDS",
    "OdometryOptions",
    "align_options_from_dict",
    "align_options_to_dict",
    "build_options",
]

MODES = ("frame", "keyframe")

#: Default prior information (diagonal, ``[v; w]`` order, 1/m^2 and 1/rad^2). It has to be
#: weighed against the alignment's own information, which treats every pixel as an independent
#: measurement and is about 1e10 per axis for 640x480 TUM frames (a standard deviation of 10 um):
#: a prior with a physically plausible spread of millimetres (1e5) has no effect at all. 1e8 (a
#: 0.1 mm / 0.006 deg spread per frame, about 1 % of the image term) is the strongest value that
#: did not hurt on the first 37 frames of TUM fr1/xyz; 1e9 already doubled the ATE there.
DEFAULT_PRIOR_INFORMATION = (1.0e8, 1.0e8, 1.0e8, 1.0e8, 1.0e8, 1.0e8)


def _align_field_names() -> Tuple[str, ...]:
    probe = AlignOptions()
    return tuple(
        name
        for name in dir(probe)
        if not name.startswith("_") and not callable(getattr(probe, name))
    )


#: Names of the :class:`densevo.AlignOptions` fields (settable attributes).
ALIGN_FIELDS: Tuple[str, ...] = _align_field_names()


#: Weight-function options whose parameter (``<name>_param``) refers to them; they are applied
#: before any other field, so that the parameter never depends on the order of the keys.
WEIGHT_FIELDS: Tuple[str, ...] = ("weight", "depth_weight")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def align_options_to_dict(options: AlignOptions) -> Dict[str, Any]:
    """All fields of an :class:`~densevo.AlignOptions` as plain Python values (JSON-ready).

    ``AlignOptions(**align_options_to_dict(o))`` is an equal copy of ``o``.
    """
    return {name: _plain(getattr(options, name)) for name in ALIGN_FIELDS}


def align_options_from_dict(values: Mapping[str, Any]) -> AlignOptions:
    """Build :class:`~densevo.AlignOptions` from a mapping of field names to values.

    Unknown names and bad values raise :class:`InputError` (a ``ValueError``) naming the field;
    type errors of the extension (e.g. a string for an integer field) are reported the same way.
    """
    unknown = sorted(set(values) - set(ALIGN_FIELDS))
    if unknown:
        raise InputError(
            f"unknown alignment option {unknown[0]!r} (known: {', '.join(ALIGN_FIELDS)})"
        )
    options = AlignOptions()
    # A weight function before its parameter: the parameter given with a function is meant for
    # that function, wherever it stands in the mapping (a file lists keys in any order).
    for name, value in sorted(values.items(), key=lambda item: item[0] not in WEIGHT_FIELDS):
        if isinstance(value, bool) and not isinstance(getattr(options, name), bool):
            # bool is an int in Python; "levels = true" in a config file is a mistake.
            raise InputError(f"alignment option {name}: expected a number, got {value!r}")
        try:
            setattr(options, name, value)
        except TypeError:
            current = getattr(options, name)
            expected = type(current).__name__ if not isinstance(current, np.ndarray) else "array"
            raise InputError(
                f"alignment option {name}: expected {expected}, got {value!r}"
            ) from None
        except ValueError as exc:
            raise InputError(f"alignment option {exc}") from None
    try:
        options.validate()
    except ValueError as exc:
        raise InputError(f"alignment options: {exc}") from None
    return options


def _copy_align(options: AlignOptions) -> AlignOptions:
    return align_options_from_dict(align_options_to_dict(options))


@dataclass
class OdometryOptions:
    """Settings of :class:`Odometry`.

    Attributes:
        mode: ``'frame'`` (align each frame with the previous one) or ``'keyframe'`` (align with
            the current keyframe). The default is the more accurate one on the TUM fr1/xyz data
            (37 frames of TUM fr1/xyz).
        align: :class:`densevo.AlignOptions` of every alignment (copied; its
            ``prior_information`` is replaced, see ``use_prior``).
        use_prior: use the constant-velocity prediction as a motion prior (ICRA 2013, Sec. III-E)
            with information ``prior_information``; when false the alignment has no prior.
        prior_information: 6 diagonal values (``[v; w]``, 1/m^2 and 1/rad^2) or a 6x6 matrix.
        keyframe_max_translation: keyframe mode: new keyframe when the camera is farther than
            this from the keyframe (metres).
        keyframe_max_rotation_deg: keyframe mode: new keyframe when the camera has turned more
            than this from the keyframe (degrees).
        keyframe_min_entropy_ratio: keyframe mode: new keyframe when the entropy ratio
            ``H(current) / H(first frame after the keyframe)`` falls below this (IROS 2013 uses
            0.9); 0 disables the test.
        depth_scale: raw uint16 depth units per metre (TUM: 5000).
        min_depth, max_depth: depth range kept by :class:`densevo.RgbdFrame` (metres).
        min_valid_depth: a frame with a smaller share of pixels with valid depth is not aligned
            and fails with status ``'no_depth'`` (0 disables the test).
        min_depth_agreement: an alignment that succeeded fails with status
            ``'depth_mismatch'`` when a smaller share of the reference points it moves into the
            current frame lands on the depth measured there (:func:`depth_agreement`; 0
            disables the test).
        rotation_search_agreement: when an alignment fails, or its depth agreement is below
            this, it is tried again from the initial guess turned by ``rotation_search_deg``
            about the camera's x and y axes (8 guesses, each aligned on the coarsest level only
            and ranked by depth agreement; the best is aligned in full), and the retry is kept
            when it passes with a higher depth agreement. This widens the basin of convergence
            for fast rotations (a turn of 8 deg between frames from a still prediction) at the
            cost of the retries, on the frames that need them only. 0 disables it.
        rotation_search_deg: the turn of those guesses (degrees, > 0).
    """

    mode: str = "frame"
    align: AlignOptions = field(default_factory=AlignOptions)
    use_prior: bool = False
    prior_information: Any = DEFAULT_PRIOR_INFORMATION
    keyframe_max_translation: float = 0.15
    keyframe_max_rotation_deg: float = 10.0
    keyframe_min_entropy_ratio: float = 0.9
    depth_scale: float = DEPTH_SCALE
    min_depth: float = 0.1
    max_depth: float = 10.0
    min_valid_depth: float = 0.01
    min_depth_agreement: float = 0.5
    rotation_search_agreement: float = 0.8
    rotation_search_deg: float = 5.0

    def validate(self) -> None:
        """Raise :class:`InputError` (a ``ValueError``) naming the first invalid field."""
        if self.mode not in MODES:
            raise InputError(f"mode must be 'frame' or 'keyframe', got {self.mode!r}")
        if not isinstance(self.align, AlignOptions):
            raise InputError(
                f"align must be a densevo.AlignOptions, got {type(self.align).__name__}"
            )
        if not isinstance(self.use_prior, (bool, np.bool_)):
            raise InputError(f"use_prior must be true or false, got {self.use_prior!r}")
        self.prior_matrix()
        for name, lo, allow_zero in (
            ("keyframe_max_translation", 0.0, False),
            ("keyframe_max_rotation_deg", 0.0, False),
            ("keyframe_min_entropy_ratio", 0.0, True),
            ("depth_scale", 0.0, False),
            ("min_depth", 0.0, True),
            ("max_depth", 0.0, False),
            ("min_valid_depth", 0.0, True),
            ("min_depth_agreement", 0.0, True),
            ("rotation_search_agreement", 0.0, True),
            ("rotation_search_deg", 0.0, False),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise InputError(f"{name} must be a number, got {value!r}")
            try:
                value = float(value)
            except OverflowError:
                value = math.inf  # an integer beyond the float range: reported as not finite
            if not math.isfinite(value) or value < lo or (value == lo and not allow_zero):
                bound = ">= 0" if allow_zero else "> 0"
                raise InputError(f"{name} must be a finite number {bound}, got {value!r}")
        for name in ("min_valid_depth", "min_depth_agreement", "rotation_search_agreement"):
            if float(getattr(self, name)) > 1.0:
                raise InputError(f"{name} must be a share in [0, 1], got {getattr(self, name)!r}")
        if self.keyframe_min_entropy_ratio >= 1.0:
            raise InputError(
                "keyframe_min_entropy_ratio must be below 1 (the first frame's ratio is 1), "
                f"got {self.keyframe_min_entropy_ratio!r}"
            )
        if self.min_depth >= self.max_depth:
            raise InputError(
                f"min_depth ({self.min_depth!r}) must be smaller than max_depth "
                f"({self.max_depth!r})"
            )

    def prior_matrix(self) -> np.ndarray:
        """``prior_information`` as a 6x6 symmetric positive semi-definite matrix."""
        try:
            P = np.asarray(self.prior_information, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise InputError(
                f"prior_information must be 6 numbers or a 6x6 matrix, got "
                f"{self.prior_information!r}"
            ) from None
        if P.shape == (6,):
            P = np.diag(P)
        if P.shape != (6, 6):
            raise InputError(
                f"prior_information must be 6 numbers or a 6x6 matrix, got shape {P.shape}"
            )
        if not np.all(np.isfinite(P)):
            raise InputError("prior_information must be finite")
        if np.max(np.abs(P - P.T)) > 1e-9 * max(1.0, float(np.max(np.abs(P)))):
            raise InputError("prior_information must be symmetric")
        if np.min(np.linalg.eigvalsh(P)) < -1e-9 * max(1.0, float(np.max(np.abs(P)))):
            raise InputError("prior_information must be positive semi-definite")
        return P

    def effective_align(self) -> AlignOptions:
        """A copy of :attr:`align` with the prior information this odometry uses (zero without
        ``use_prior``)."""
        options = _copy_align(self.align)
        options.prior_information = self.prior_matrix() if self.use_prior else np.zeros((6, 6))
        return options

    def copy(self) -> "OdometryOptions":
        """A deep copy (the :class:`AlignOptions` too)."""
        return replace(self, align=_copy_align(self.align))

    def to_dict(self) -> Dict[str, Any]:
        """Plain values (JSON-ready): the odometry fields and ``align`` as a nested dict."""
        out: Dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = align_options_to_dict(value) if f.name == "align" else _plain(value)
        return out

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        """Names of the odometry fields (without ``align``)."""
        return tuple(f.name for f in fields(cls) if f.name != "align")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "OdometryOptions":
        """Build options from a flat or nested mapping, e.g. a parsed config file.

        Keys are odometry field names, :class:`AlignOptions` field names (flat), or ``align`` /
        ``odometry`` sub-mappings holding those. ``prior_information`` is the odometry field
        (it feeds the alignment when ``use_prior`` is on). Unknown keys and bad values raise
        :class:`InputError` naming the key.
        """
        odo: Dict[str, Any] = {}
        alg: Dict[str, Any] = {}
        names = cls.field_names()

        def take(key: str, value: Any, section: Optional[str]) -> None:
            # prior_information belongs to the odometry in any section: it is what use_prior
            # switches on, so an alignment-level copy would be silently overwritten.
            if key in names and (section != "align" or key == "prior_information"):
                odo[key] = value
            elif key in ALIGN_FIELDS and section != "odometry":
                alg[key] = value
            else:
                where = f"[{section}] " if section else ""
                known = {"align": ALIGN_FIELDS, "odometry": names}.get(
                    str(section), names + ALIGN_FIELDS
                )
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = (
                    f"did you mean {close[0]!r}?" if close else
                    f"odometry options: {', '.join(names)}; alignment options: "
                    f"{', '.join(ALIGN_FIELDS)}"
                )
                raise InputError(f"unknown option {where}{key!r} ({hint})")

        for key, value in values.items():
            if key in ("align", "odometry") and isinstance(value, Mapping):
                for sub_key, sub_value in value.items():
                    take(sub_key, sub_value, key)
            else:
                take(key, value, None)
        for key in ("keyframe_max_translation", "keyframe_max_rotation_deg",
                    "keyframe_min_entropy_ratio", "depth_scale", "min_depth", "max_depth",
                    "min_valid_depth", "min_depth_agreement"):
            if key in odo and isinstance(odo[key], int) and not isinstance(odo[key], bool):
                try:
                    odo[key] = float(odo[key])
                except OverflowError:
                    raise InputError(f"{key} must be a finite number, got an integer beyond "
                                     "the range of floating point numbers") from None
        options = cls(align=align_options_from_dict(alg), **odo)
        options.validate()
        return options




def build_options(
    config: Optional[Mapping[str, Any]] = None,
    source: str = "config",
    overrides: Optional[Mapping[str, Any]] = None,
) -> OdometryOptions:
    """:class:`OdometryOptions` from a config mapping (e.g. :func:`densevo.io.read_config`),
    then ``overrides`` (command-line values, ``None`` meaning "not given") applied on top. Errors
    are prefixed with ``source``."""
    values: Dict[str, Any] = {}
    for key, value in (config or {}).items():
        if key in ("align", "odometry") and isinstance(value, Mapping):
            values.setdefault(key, {}).update(value)
        else:
            values[key] = value
    try:
        options = OdometryOptions.from_dict(values)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key == "threads":
            try:
                options.align.threads = int(value)
                options.align.validate()
            except (TypeError, ValueError) as exc:
                raise InputError(f"--threads: {exc}") from None
        else:
            setattr(options, key, value)
    options.validate()
    return options
