"""L-PC localisation against the G-PC (seed 001 §2.3, §3.2.2, §3.3, Fig. 10).

Modules: config (LpcConfig), register (keypoints, FPFH, global and gated
RANSAC, ICP), localize (LpcResult, localize_lpc, pose_error; prepare_map: a G-PC's
features once for many queries), accumulate
(accumulate_lpc: the sweeps of a moving platform in one frame, by kiss-icp),
growth (lpc_growth_curve: error against L-PC length; write_growth_figure, its picture).
"""

from stages.lpc.accumulate import Accumulated, accumulate_lpc
from stages.lpc.config import LpcConfig
from stages.lpc.growth import GrowthStep, lpc_growth_curve, write_growth_figure
from stages.lpc.localize import LpcMap, LpcResult, localize_lpc, pose_error, prepare_map

__all__ = ["Accumulated", "GrowthStep", "LpcConfig", "LpcMap", "LpcResult", "accumulate_lpc", "localize_lpc",
           "lpc_growth_curve", "pose_error", "prepare_map",
           "write_growth_figure"]
