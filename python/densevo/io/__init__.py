"""Datasets, images, cameras and trajectories (pure Python: numpy and Pillow only).

- :mod:`densevo.io.tum`: TUM RGB-D folders (``load_sequence``), list files, time association and
  image readers.
- :mod:`densevo.io.camera_presets`: :class:`CameraSpec`, the TUM presets and ``parse_camera``.
- :mod:`densevo.io.trajectory`: :class:`Trajectory`, TUM trajectory files and quaternions.
- :mod:`densevo.io.camera_file`: ``camera.txt`` of a sequence folder and the choice of a run's
  camera.
- :mod:`densevo.io.resume`: the per-frame sidecar of a run and the check for resuming it.
- :mod:`densevo.io.config`: TOML / JSON config files.
"""

from .camera_file import (
    camera_list,
    read_camera_file,
    resolve_camera,
    scale_camera,
    write_camera_file,
)
from .camera_presets import CAMERA_PRESETS, CameraSpec, parse_camera, preset_for_folder
from .config import read_config
from .resume import (
    FramesWriter,
    load_resume_state,
    open_outputs,
    read_frames,
    run_settings,
    sidecar_path,
)
from .trajectory import (
    Trajectory,
    TrajectoryWriter,
    quaternion_to_rotation,
    read_trajectory,
    rotation_to_quaternion,
    write_trajectory,
)
from .tum import (
    DEPTH_SCALE,
    TumSequence,
    associate,
    load_sequence,
    read_depth,
    read_file_list,
    read_frame_pair,
    read_rgb,
)

__all__ = [
    "CAMERA_PRESETS",
    "DEPTH_SCALE",
    "CameraSpec",
    "FramesWriter",
    "Trajectory",
    "TrajectoryWriter",
    "TumSequence",
    "associate",
    "camera_list",
    "load_resume_state",
    "load_sequence",
    "open_outputs",
    "parse_camera",
    "preset_for_folder",
    "quaternion_to_rotation",
    "read_camera_file",
    "read_config",
    "read_depth",
    "read_file_list",
    "read_frame_pair",
    "read_frames",
    "read_rgb",
    "read_trajectory",
    "resolve_camera",
    "rotation_to_quaternion",
    "run_settings",
    "scale_camera",
    "sidecar_path",
    "write_camera_file",
    "write_trajectory",
]
