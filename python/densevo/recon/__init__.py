"""Dense reconstruction around the tracker: TSDF fusion of the depth along a trajectory.

:mod:`densevo.recon.frames` (undistorted colour and depth; numpy and the core only) and
:mod:`densevo.recon.tsdf` (fusion, meshes and clouds; needs the optional extra ``[recon]``,
Open3D, imported only when a volume is made).
"""

from .frames import FrameUndistorter
from .tsdf import FusionOptions, TsdfFusion, fuse_sequence, poses_for_frames, write_outputs

__all__ = ["FrameUndistorter", "FusionOptions", "TsdfFusion", "fuse_sequence",
           "poses_for_frames", "write_outputs"]
