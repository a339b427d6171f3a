"""High-level controller: reference paths in the parallel transport frame and the path-following law."""

from .config import HLCConfig
from .hlc import HLCCommand, PathFollowingHLC, TipPose
from .path import (FrameSample, ReferencePath, from_curvatures, from_points, helix_path, paper_path,
                   read_points_csv, straight_path)
from .stability import StabilityReport, check_stability

ParallelTransportFrame = FrameSample  # the paper's name for {P}(s)

__all__ = ["HLCConfig", "HLCCommand", "PathFollowingHLC", "TipPose", "FrameSample", "ReferencePath",
           "ParallelTransportFrame", "from_curvatures", "from_points", "helix_path", "paper_path",
           "read_points_csv", "straight_path", "StabilityReport", "check_stability"]
