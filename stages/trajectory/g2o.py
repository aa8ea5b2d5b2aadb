"""Pose graphs as g2o files (gtsam.writeG2o / gtsam.readG2o) and their optimisation.

The g2o format holds pose vertices and relative-pose edges with information
matrices only: gtsam.writeG2o refuses robust noise models and silently skips
priors and GPS factors, so write_g2o writes the between factors with their
Gaussian part and reports what it left out.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from pipeline.errors import InputError
from stages.trajectory.config import FusionConfig

_BETWEEN = (gtsam.BetweenFactorPose3, gtsam.BetweenFactorPose2)


def write_g2o(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, path: Path | str) -> dict[str, int]:
    """Write the poses and the relative-pose factors of graph as g2o; counts of what was written and left out."""
    out = gtsam.NonlinearFactorGraph()
    left_out = 0
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None or not isinstance(f, _BETWEEN):
            left_out += 1
            continue
        noise = f.noiseModel()
        if isinstance(noise, gtsam.noiseModel.Robust):  # g2o stores the information matrix, no kernel
            noise = noise.noise()
        keys = f.keys()
        out.add(type(f)(keys[0], keys[1], f.measured(), noise))  # type: ignore[arg-type]
    gtsam.writeG2o(out, values, str(path))
    return {"vertices": int(values.size()), "edges": int(out.size()), "factors_left_out": left_out}


def read_g2o(path: Path | str, is3d: bool = True) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """gtsam.readG2o: the factor graph (between factors) and initial values of a g2o file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: g2o file not found")
    try:
        return gtsam.readG2o(str(p), is3d)
    except RuntimeError as exc:
        raise InputError(f"{p}: not a readable g2o file ({exc})") from None


def optimise_pose_graph(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                        config: FusionConfig | None = None) -> tuple[gtsam.Values, dict[str, Any]]:
    """Levenberg-Marquardt on a pose graph, its gauge fixed by a tight prior on the smallest key."""
    cfg = config or FusionConfig.model_validate({})
    g = gtsam.NonlinearFactorGraph(graph)
    keys = sorted(int(k) for k in values.keys())
    if not keys:
        raise InputError("optimise_pose_graph: no poses")
    k0 = keys[0]
    if values.exists(k0) and _is_pose3(values, k0):
        g.add(gtsam.PriorFactorPose3(k0, values.atPose3(k0), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    else:
        g.add(gtsam.PriorFactorPose2(k0, values.atPose2(k0), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(cfg.max_iterations)
    params.setRelativeErrorTol(cfg.relative_error_tol)
    t0 = time.perf_counter()
    err0 = g.error(values)
    opt = gtsam.LevenbergMarquardtOptimizer(g, values, params)
    result = opt.optimize()
    return result, {"n_poses": len(keys), "n_factors": int(graph.size()), "error_initial": float(err0),
                    "error_final": float(g.error(result)), "iterations": int(opt.iterations()),
                    "elapsed_s": round(time.perf_counter() - t0, 3)}


def _is_pose3(values: gtsam.Values, key: int) -> bool:
    try:
        values.atPose3(key)
    except RuntimeError:
        return False
    return True


def poses_of(values: gtsam.Values) -> np.ndarray:
    """Poses (M, 4, 4) of the Pose3 values, by ascending key."""
    return np.stack([values.atPose3(int(k)).matrix() for k in sorted(int(k) for k in values.keys())])
