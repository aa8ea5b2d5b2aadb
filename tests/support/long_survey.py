"""A long survey for memory and growth tests: minutes of video whose frames are made one at a time.

`build_long_survey(root, seconds)` writes `<root>/<FIELD>/<DATE>/` (the layout of
`survey_builders.build_survey`) with a camera looking straight down from a robot
that drives north at constant speed: the video is a wide random texture panned
`PAN_PX` pixels per frame (ground moving past), so keyframes come at a steady
rate (one per `min_parallax_px / PAN_PX` frames), every frame is equally sharp
and textured, and an NMEA log (GGA + RMC + GST at `survey_media.GNSS_RATE_HZ`)
follows the same motion over the whole video. Neither the video nor the texture
of the whole survey is ever held in memory: the texture is one periodic tile.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

import survey_media as m
from survey_builders import DATE, FIELD, K, Variant, survey_yaml, write_calibration, write_csv, write_yaml

WIDTH, HEIGHT = 640, 480
PAN_PX = 4  # image shift per frame: a keyframe every ~5 frames at the default min_parallax_px (18)
TILE_PX = 4096  # width of the periodic texture tile (2 MB grey)
CAMERA_HEIGHT_M = 1.2
M_PER_DEG_LAT = 111_320.0
# Optical frame of a camera looking down: x_cam = forward, y_cam = right, z_cam = down (roll 180 deg about x).
# Driving forward then moves the ground towards -x_cam: the image content moves left, PAN_PX per frame.
DOWN_CAMERA = {"frame": "camera", "translation": [0.4, 0.0, CAMERA_HEIGHT_M], "rpy_deg": [180.0, 0.0, 0.0]}
GNSS_MOUNT = {"frame": "gnss", "translation": [0.0, 0.0, 1.8]}


def speed_m_s(fps: int) -> float:
    """Ground speed that gives PAN_PX px per frame at fx = K[0] from CAMERA_HEIGHT_M."""
    return PAN_PX * fps * CAMERA_HEIGHT_M / K[0]


def texture_tile(seed: int = 0) -> NDArray[np.uint8]:
    """(HEIGHT, TILE_PX) grey ground: random 8 px blocks over 32 px blobs (corners everywhere, no blur)."""
    rng = np.random.default_rng(seed)
    fine = rng.integers(0, 256, (HEIGHT // 8, TILE_PX // 8)).repeat(8, 0).repeat(8, 1)
    coarse = rng.integers(0, 256, (HEIGHT // 32, TILE_PX // 32)).repeat(32, 0).repeat(32, 1)
    return ((fine + coarse) // 2).astype(np.uint8)


def frame_rgb(tile: NDArray[np.uint8], i: int) -> NDArray[np.uint8]:
    """Frame i: the tile window at PAN_PX * i (wrapping), tinted so that the colour channels differ."""
    cols = (np.arange(WIDTH) + PAN_PX * i) % tile.shape[1]
    g = tile[:, cols]
    return np.stack([g, 255 - g, g // 2 + 64], axis=2)


def write_long_video(path: Path, n: int, fps: int, codec: str = "h264") -> None:
    """n frames made and encoded one at a time (PyAV, yuv420p): memory does not depend on n."""
    import av

    tile = texture_tile()
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264" if codec == "h264" else "mpeg4", rate=fps)
        s.width, s.height, s.pix_fmt = WIDTH, HEIGHT, "yuv420p"
        if codec == "h264":
            s.options = {"crf": "23", "preset": "veryfast"}
        else:
            s.codec_context.bit_rate = 4_000_000
        for i in range(n):
            for p in s.encode(av.VideoFrame.from_ndarray(frame_rgb(tile, i), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def write_long_nmea(path: Path, t_start: float, t_end: float, fps: int) -> int:
    """GNSS epochs from t_start to t_end (inclusive) along the drive north from LAT0; returns the number of fixes."""
    v = speed_m_s(fps)
    n = int(math.floor((t_end - t_start) * m.GNSS_RATE_HZ)) + 1
    with open(path, "w") as fh:
        for k in range(n):
            t = t_start + k / m.GNSS_RATE_HZ
            lat = m.LAT0 + v * (t - m.T0) / M_PER_DEG_LAT
            fh.write("\n".join(m.nmea_fix_lines(t, lat, m.LON0)) + "\n")
    return n


def build_long_survey(root: Path, seconds: float, fps: int = 6, codec: str = "h264") -> Path:
    """Write a valid survey of `seconds` of 640x480 video at `fps` with GNSS over all of it; returns the survey folder."""
    survey = root / FIELD / DATE
    (survey / "camera").mkdir(parents=True)
    (survey / "gnss").mkdir()
    variant = Variant(gnss="nmea", lidar=None, extras=False)
    write_yaml(survey / "survey.yaml", survey_yaml(variant))
    write_yaml(survey / "rig.yaml", {"sensors": {"camera": DOWN_CAMERA, "gnss": GNSS_MOUNT}})
    write_calibration(survey / "camera" / "calibration.yaml", "plain", WIDTH, HEIGHT)
    n = int(round(seconds * fps))
    write_long_video(survey / "camera" / "run.mp4", n, fps, codec)
    write_csv(survey / "camera" / "run.csv", "frame,t", [(i, m.T0 + i / fps) for i in range(n)])
    write_long_nmea(survey / "gnss" / "receiver.nmea", m.T0 - 1.0, m.T0 + n / fps + 1.0, fps)
    (survey / "READY").touch()
    return survey
