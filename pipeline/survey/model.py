"""survey.yaml, rig.yaml and camera/calibration.yaml: pydantic models and their readers.

Unknown keys are errors that name the key and the file. rig.yaml rotations
follow SURVEY_FORMAT.md: `quaternion: [qw, qx, qy, qz]`, or `rpy_deg` as
extrinsic rotations about x, then y, then z (scipy `Rotation.from_euler("xyz")`).
The OpenCV form of the calibration (`%YAML:1.0`, `!!opencv-matrix`) is read with
`cv2.FileStorage`, the plain form with PyYAML.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from scipy.spatial.transform import Rotation

from pipeline.survey.problems import Problems
from pipeline.types import Calibration, Rig, SensorMount


class CameraMeta(BaseModel):
    """survey.yaml `camera:`."""

    model_config = ConfigDict(extra="forbid")
    time_offset_s: float = Field(default=0.0, description="Added to every camera timestamp (clock sync).")


class LidarMeta(BaseModel):
    """survey.yaml `lidar:`."""

    model_config = ConfigDict(extra="forbid")
    topics: list[str] | None = Field(default=None, description="Bag topics to read; default: every cloud/scan topic.")


class SurveyMeta(BaseModel):
    """survey.yaml of one survey folder."""

    model_config = ConfigDict(extra="forbid")
    field: str = Field(description="Field name; must equal the parent folder name.")
    date: dt.date = Field(description="Collection date; must equal the folder name (YYYY-MM-DD).")
    platform: str | None = Field(default=None, description="Free text.")
    notes: str | None = Field(default=None, description="Free text.")
    camera: CameraMeta = Field(default_factory=lambda: CameraMeta(), description="Camera settings.")
    lidar: LidarMeta = Field(default_factory=lambda: LidarMeta(), description="Lidar settings.")

    @field_validator("date", mode="before")
    @classmethod
    def _iso_date(cls, value: object) -> object:
        # pydantic would take an int as a Unix time; the contract is YYYY-MM-DD only
        if isinstance(value, dt.datetime):
            raise ValueError("expected a date YYYY-MM-DD, not a date and time")
        if isinstance(value, dt.date):
            return value
        if isinstance(value, str):
            return dt.date.fromisoformat(value.strip())
        raise ValueError(f"expected a date YYYY-MM-DD, got {value!r}")


class _SensorSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frame: str | None = None
    topic: str | None = None
    translation: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    quaternion: list[float] | None = None
    rpy_deg: list[float] | None = None


class _RigSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sensors: dict[str, _SensorSpec]


def load_yaml(path: Path, problems: Problems, expect: str = "a mapping of keys") -> Any:
    """Parsed YAML of `path`, or None when it is missing, empty or unreadable (reported)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        problems.add(path, None, "missing file")
        return None
    except (OSError, UnicodeDecodeError) as exc:
        problems.add(path, None, f"cannot read: {exc}")
        return None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else None
        reason = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        problems.add(path, where, f"unreadable YAML: {reason}")
        return None
    except (ValueError, RecursionError) as exc:  # a resolver's value that cannot be built (2024-13-45), or too deep
        problems.add(path, None, f"unreadable YAML: {type(exc).__name__}: {exc}")
        return None
    if data is None:
        problems.add(path, None, f"empty file, expected {expect}")
    return data


def report_validation(path: Path, exc: ValidationError, problems: Problems, prefix: str = "") -> None:
    """One problem per pydantic error, naming the key."""
    for err in exc.errors():
        key = prefix + ".".join(str(p) for p in err["loc"])
        if err["type"] == "extra_forbidden":
            problems.add(path, f"key {key}", f"unknown key '{err['loc'][-1]}' in {path.name}")
        elif err["type"] == "missing":
            problems.add(path, f"key {key}", f"missing key '{err['loc'][-1]}' in {path.name}")
        else:
            problems.add(path, f"key {key}", f"{err['msg']} (got {err.get('input')!r})")


def read_survey_meta(path: Path, problems: Problems) -> SurveyMeta | None:
    data = load_yaml(path, problems, expect="the keys field and date")
    if data is None:
        return None
    if not isinstance(data, dict):
        problems.add(path, None, f"expected a mapping of keys, got {type(data).__name__}")
        return None
    try:
        return SurveyMeta.model_validate(data)
    except ValidationError as exc:
        report_validation(path, exc, problems)
        return None


def _rotation(path: Path, name: str, spec: _SensorSpec, tol: float, problems: Problems) -> np.ndarray | None:
    key = f"key sensors.{name}"
    if spec.quaternion is not None and spec.rpy_deg is not None:
        problems.add(path, key, f"sensor '{name}' gives both quaternion and rpy_deg; give one")
        return None
    if spec.quaternion is not None:
        q = np.asarray(spec.quaternion, dtype=np.float64)
        if q.shape != (4,):
            problems.add(path, f"{key}.quaternion", f"quaternion has {q.size} values, expected 4 [qw, qx, qy, qz]")
            return None
        norm = float(np.linalg.norm(q))
        if not np.isfinite(norm) or abs(norm - 1.0) > tol:
            problems.add(path, f"{key}.quaternion", f"quaternion {spec.quaternion} is not unit (|q| = {norm:.6g})")
            return None
        qw, qx, qy, qz = q / norm
        return Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
    if spec.rpy_deg is not None:
        rpy = np.asarray(spec.rpy_deg, dtype=np.float64)
        if rpy.shape != (3,) or not np.all(np.isfinite(rpy)):
            problems.add(path, f"{key}.rpy_deg", f"rpy_deg has {rpy.size} values, expected 3 [roll, pitch, yaw]")
            return None
        return Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    return np.eye(3)


def read_rig(path: Path, problems: Problems, quaternion_norm_tol: float = 1e-3) -> Rig | None:
    data = load_yaml(path, problems, expect="the key sensors")
    if data is None:
        return None
    if not isinstance(data, dict):
        problems.add(path, None, f"expected a mapping with key sensors, got {type(data).__name__}")
        return None
    try:
        spec = _RigSpec.model_validate(data)
    except ValidationError as exc:
        report_validation(path, exc, problems)
        return None
    mounts: dict[str, SensorMount] = {}
    ok = True
    for name, sensor in spec.sensors.items():
        rot = _rotation(path, name, sensor, quaternion_norm_tol, problems)
        trans = np.asarray(sensor.translation, dtype=np.float64)
        if trans.shape != (3,) or not np.all(np.isfinite(trans)):
            problems.add(path, f"key sensors.{name}.translation", f"translation has {trans.size} values, expected 3")
            rot = None
        if rot is None:
            ok = False
            continue
        T = np.eye(4)
        T[:3, :3] = rot
        T[:3, 3] = trans
        mounts[name] = SensorMount(frame=sensor.frame or name, topic=sensor.topic, T_base_sensor=T)
    return Rig(sensors=mounts) if ok else None


_ROS_CAMERA_INFO_KEYS = {"camera_name", "distortion_model", "rectification_matrix", "projection_matrix"}


def _matrix_values(value: object) -> list[float] | None:
    """Values of a plain list, a nested list or a ROS camera_info {rows, cols, data} mapping."""
    if isinstance(value, dict) and "data" in value:
        value = value["data"]
    if isinstance(value, list):
        flat: list[Any] = []
        for v in value:
            flat.extend(v if isinstance(v, list) else [v])
        try:
            return [float(v) for v in flat]
        except (TypeError, ValueError, OverflowError):  # OverflowError: an integer too large for a float
            return None
    return None


def _opencv_form(text: str) -> bool:
    return text.lstrip().startswith("%YAML:1") or "!!opencv-matrix" in text


def _read_filestorage(path: Path, problems: Problems) -> dict[str, Any] | None:
    import cv2  # only this form needs OpenCV

    def unreadable(exc: Exception) -> None:
        cause = exc.__cause__ or exc.__context__ or exc if isinstance(exc, SystemError) else exc
        lines = str(cause).strip().splitlines() or [type(cause).__name__]
        problems.add(path, None, f"unreadable OpenCV FileStorage YAML: {lines[-1]}")

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # a parse error reaches Python as SystemError from cv2.error
        unreadable(exc)
        return None
    try:
        out: dict[str, Any] = {}
        for key in fs.root().keys():
            node = fs.getNode(key)
            if node.isInt() or node.isReal():
                out[key] = node.real()
            elif node.isString():
                out[key] = node.string()
            elif node.isSeq():
                out[key] = [node.at(i).real() for i in range(node.size())]
            else:
                mat = node.mat()
                out[key] = None if mat is None else mat.astype(np.float64).ravel().tolist()
        return out
    except (cv2.error, SystemError) as exc:  # e.g. an !!opencv-matrix whose data does not fill rows x cols
        unreadable(exc)
        return None
    finally:
        fs.release()


def read_calibration(path: Path, problems: Problems) -> Calibration | None:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        problems.add(path, None, "missing file: camera/ needs calibration.yaml")
        return None
    except (OSError, UnicodeDecodeError) as exc:
        problems.add(path, None, f"cannot read: {exc}")
        return None
    data = _read_filestorage(path, problems) if _opencv_form(text) else load_yaml(path, problems)
    if data is None:
        return None
    if not isinstance(data, dict):
        problems.add(path, None, f"expected a mapping of keys, got {type(data).__name__}")
        return None
    known = {"image_width", "image_height", "camera_matrix", "distortion_coefficients"}
    before = problems.count()
    for key in data:
        if key not in known | _ROS_CAMERA_INFO_KEYS:
            problems.add(path, f"key {key}", f"unknown key '{key}' in {path.name}")
    for key in sorted(known - set(data)):
        problems.add(path, f"key {key}", f"missing key '{key}' in {path.name}")
    if problems.count() > before:
        return None
    size: list[int] = []
    for key in ("image_width", "image_height"):
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 2**31 or v != int(v):
            problems.add(path, f"key {key}", f"{key} must be a positive integer, got {v!r}")
        else:
            size.append(int(v))
    k = _matrix_values(data["camera_matrix"])
    if k is None or len(k) != 9 or not np.all(np.isfinite(k)):
        n = "no numbers" if k is None else f"{len(k)} values"
        problems.add(path, "key camera_matrix", f"camera_matrix has {n}, expected 9 (row-major 3x3)")
    d = _matrix_values(data["distortion_coefficients"])
    if d is None or len(d) not in (4, 5, 8) or not np.all(np.isfinite(d)):
        n = "no numbers" if d is None else f"{len(d)} values"
        problems.add(path, "key distortion_coefficients", f"distortion_coefficients has {n}, expected 4, 5 or 8")
    if problems.count() > before or k is None or d is None or len(size) != 2:
        return None
    K = np.asarray(k, dtype=np.float64).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0) or not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        problems.add(path, "key camera_matrix", f"camera_matrix {k} is not [fx,0,cx,0,fy,cy,0,0,1] with fx, fy > 0")
        return None
    if not (0 <= K[0, 2] <= size[0] and 0 <= K[1, 2] <= size[1]):
        problems.add(path, "key camera_matrix", f"principal point ({K[0, 2]}, {K[1, 2]}) is outside the {size[0]}x{size[1]} image")
        return None
    return Calibration(width=size[0], height=size[1], K=K, dist=np.asarray(d, dtype=np.float64))
