"""The lidar trajectory (issue 4): kiss-icp odometry with degeneracy, deskew, pushbroom assembly, gtsam fusion.

Pure stage functions over typed inputs and one config (TrajectoryConfig):
- deskew.deskew / sweep_motion: constant-velocity motion compensation of a sweep;
- odometry.kiss_icp_odometry: kiss-icp through its Python API, streaming, with the
  conditioning of each registration (degeneracy.py) and with_disagreement against wheel odometry/GNSS;
- pushbroom.assemble_pushbroom: 2-D scans placed by the trajectory, streamed in chunks (seed 001 §2.3);
- camera.camera_base_trajectory / keys_with_keyframes: the camera map's base_link poses as a fusion input;
- fusion.fuse_trajectory: lidar + wheel odometry + camera map + GNSS in a robust gtsam pose graph, field ENU;
- lanes.cross_lane_factors: the lanes' clouds registered onto each other, as loop closures for the fusion;
- ground.refine_on_ground: the final trajectory's height, roll and pitch refined on the soil every lidar sees;
- structure.refine_on_structure: then its x, y and heading on the plants and posts seen from several places;
- g2o.write_g2o / read_g2o / optimise_pose_graph.
"""

from stages.trajectory import se3
from stages.trajectory.camera import camera_base_trajectory, keys_with_keyframes
from stages.trajectory.config import TrajectoryConfig, kiss_config
from stages.trajectory.deskew import deskew, sweep_motion
from stages.trajectory.fusion import FusedTrajectory, fuse_trajectory
from stages.trajectory.g2o import optimise_pose_graph, read_g2o, write_g2o
from stages.trajectory.ground import RefinedTrajectory, refine_on_ground
from stages.trajectory.inputs import GnssEnu, gnss_enu
from stages.trajectory.lanes import LaneFactors, cross_lane_factors, find_lanes
from stages.trajectory.odometry import OdometryResult, kiss_icp_odometry, with_disagreement
from stages.trajectory.pushbroom import PushbroomReport, assemble_pushbroom
from stages.trajectory.structure import refine_on_structure

__all__ = [
    "FusedTrajectory", "GnssEnu", "LaneFactors", "cross_lane_factors", "find_lanes", "OdometryResult", "PushbroomReport", "RefinedTrajectory", "refine_on_ground", "refine_on_structure", "TrajectoryConfig", "assemble_pushbroom",
    "camera_base_trajectory", "deskew", "fuse_trajectory", "gnss_enu", "keys_with_keyframes", "kiss_config",
    "kiss_icp_odometry", "optimise_pose_graph", "read_g2o", "se3", "sweep_motion", "with_disagreement", "write_g2o",
]
