"""L-PC localisation against the G-PC (seed 001 §2.3, §3.2.2, §3.3, Fig. 10).

Modules: config (LpcConfig), register (keypoints, FPFH, global and gated
RANSAC, ICP), localize (LpcResult, localize_lpc, pose_error), growth
(lpc_growth_curve: error against L-PC length).
"""

from stages.lpc.config import LpcConfig
from stages.lpc.growth import GrowthStep, lpc_growth_curve
from stages.lpc.localize import LpcResult, localize_lpc, pose_error

__all__ = ["GrowthStep", "LpcConfig", "LpcResult", "localize_lpc", "lpc_growth_curve", "pose_error"]
