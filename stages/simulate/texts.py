"""The small text files of a simulated survey: YAML headers, ground truth, query lists.

Formats follow SURVEY_FORMAT.md exactly; numbers have fixed precision so the
bytes repeat for a seed. Conventions the format leaves open are fixed here
and stated in survey.yaml's notes: stations' heading_deg is the ENU yaw
(counter-clockwise from east, like the map's yaw_deg); files in images.csv,
sweeps.csv and queries.csv are relative to queries/.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stages.simulate.path import rot_ypr, stations
from stages.simulate.camera import camera_matrix
from stages.simulate.rig import SCAN_TOPICS, TOPIC_TOP, rig_yaml
from stages.simulate.writer import SurveyWriter

if TYPE_CHECKING:
    from stages.simulate.survey import Context

F64 = NDArray[np.float64]


def quat_wxyz(R: F64) -> F64:
    """Quaternions (N, 4) [qw, qx, qy, qz] of rotations (N, 3, 3), sign chosen continuous along N, qw >= 0 first."""
    q = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]  # scipy is scalar-last
    if len(q) and q[0, 0] < 0:
        q[0] = -q[0]
    for i in range(1, len(q)):  # no sign flips between neighbours: interpolation-friendly
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def write_static(w: SurveyWriter, ctx: Context) -> None:
    """survey.yaml, rig.yaml and camera/calibration.yaml."""
    cfg = ctx.cfg
    lay = cfg.layout
    notes = (f"farmmap simulate, seed {cfg.seed}: synthetic strip-cropping field, {len(lay.rows)} rows "
             f"({'/'.join(lay.rows)}), serpentine at {cfg.speed_mps:.3f} m/s, GNSS {cfg.gnss_noise}. "
             "stations.csv heading_deg is ENU yaw (counter-clockwise from east). "
             "Query files are relative to queries/. GGA altitude is the ellipsoidal height (geoid separation 0).")
    topics = ", ".join([TOPIC_TOP, *SCAN_TOPICS.values()])
    w.text("survey.yaml", f"field: {ctx.field.field}\ndate: {ctx.date.isoformat()}\nplatform: {cfg.platform}\n"
                          f"notes: \"{notes}\"\ncamera:\n  time_offset_s: 0.0\nlidar:\n  topics: [{topics}]\n")
    w.text("rig.yaml", rig_yaml(ctx.mounts))
    K = camera_matrix(cfg)
    w.text("camera/calibration.yaml",
           f"image_width: {cfg.image_width}\nimage_height: {cfg.image_height}\n"
           f"camera_matrix: [{', '.join(repr(float(v)) for v in K.ravel())}]\n"
           f"distortion_coefficients: [{', '.join(repr(float(v)) for v in cfg.camera_distortion)}]\n")


def write_ground_truth(w: SurveyWriter, ctx: Context, queries: list[tuple[str, float, F64, F64]],
                       sequences: list[list[tuple[str, float, F64, F64]]]) -> None:
    """ground_truth/: trajectory, plants, stations, queries (evaluation only); the true pose of every sweep of
    each query's sequence (sequences[i] for queries[i]) too."""
    tr = ctx.traj
    q = quat_wxyz(rot_ypr(tr.ypr))
    w.csv("ground_truth/trajectory.csv", "t,x,y,z,qw,qx,qy,qz",
          [tr.t + ctx.epoch0, *tr.xyz.T, *q.T], ["%.6f"] + ["%.5f"] * 3 + ["%.8f"] * 4)
    sc = ctx.scene
    w.csv("ground_truth/plants.csv", "plant_id,x,y,radius_m,height_m,species",
          [[p.plant_id for p in sc.plants], [p.x for p in sc.plants], [p.y for p in sc.plants],
           [m.radius_m for m in sc.meshes], [m.height_m for m in sc.meshes], [p.species for p in sc.plants]],
          ["%s", "%.4f", "%.4f", "%.4f", "%.4f", "%s"])
    st = stations(ctx.cfg, tr, ctx.path)
    w.csv("ground_truth/stations.csv", "name,x,y,heading_deg",
          [[s.name for s in st], [s.x for s in st], [s.y for s in st], [s.heading_deg for s in st]],
          ["%s", "%.4f", "%.4f", "%.3f"])
    files, pos, rots = [], [], []
    for i, (name, _, p, R) in enumerate(queries):
        for f in (f"images/{name}.png", f"sweeps/{name}.pcd"):
            files.append(f)
            pos.append(p)
            rots.append(R)
        for name_k, _, p_k, R_k in sequences[i]:
            files.append(f"sweeps/{name_k}.pcd")
            pos.append(p_k)
            rots.append(R_k)
    qq = quat_wxyz(np.array(rots).reshape(-1, 3, 3))
    pp = np.array(pos).reshape(-1, 3)
    w.csv("ground_truth/queries.csv", "file,x,y,z,qw,qx,qy,qz", [files, *pp.T, *qq.T],
          ["%s"] + ["%.5f"] * 3 + ["%.8f"] * 4)


def write_query_lists(w: SurveyWriter, ctx: Context, queries: list[tuple[str, float, F64, F64]],
                      sequences: list[list[tuple[str, float, F64, F64]]]) -> None:
    """queries/images.csv (t,file) and queries/sweeps.csv (t,file,sensor): each query's sweep followed by the rest
    of its sequence (sequences[i] for queries[i])."""
    t = [ctx.epoch0 + q[1] for q in queries]
    w.csv("queries/images.csv", "t,file", [t, [f"images/{q[0]}.png" for q in queries]], ["%.6f", "%s"])
    sweeps = [s for i, q in enumerate(queries) for s in [q, *sequences[i]]]
    w.csv("queries/sweeps.csv", "t,file,sensor", [[ctx.epoch0 + s[1] for s in sweeps],
                                                  [f"sweeps/{s[0]}.pcd" for s in sweeps],
                                                  ["lidar_top"] * len(sweeps)], ["%.6f", "%s", "%s"])
