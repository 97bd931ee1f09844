"""Datasets, images, cameras and trajectories (pure Python: numpy and Pillow only).

- :mod:`densevo.io.tum`: TUM RGB-D folders (``load_sequence``), list files, time association and
  image readers.
- :mod:`densevo.io.camera_presets`: :class:`CameraSpec`, the TUM presets and ``parse_camera``.
- :mod:`densevo.io.trajectory`: :class:`Trajectory`, TUM trajectory files and quaternions.
- :mod:`densevo.io.loaders`: dataloaders chosen from the input (TUM, ICL-NUIM, 7-Scenes frames,
  ROS bags, RealSense recordings), all with :class:`TumSequence`'s interface.
"""

from .camera_presets import CAMERA_PRESETS, CameraSpec, parse_camera, preset_for_folder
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
    "Trajectory",
    "TrajectoryWriter",
    "TumSequence",
    "associate",
    "load_sequence",
    "parse_camera",
    "preset_for_folder",
    "quaternion_to_rotation",
    "read_depth",
    "read_file_list",
    "read_frame_pair",
    "read_rgb",
    "read_trajectory",
    "rotation_to_quaternion",
    "write_trajectory",
]
