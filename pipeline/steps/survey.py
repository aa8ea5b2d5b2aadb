"""Survey steps: validate, ingest, keyframes (see pipeline.steps)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from pipeline import geodesy
from pipeline.artefacts import StageResult, stage_key, write_report
from pipeline.config import FarmmapConfig
from pipeline.steps.common import SurveyRef, write_csv
from pipeline.survey import SurveyInvalid, open_survey, validate_survey
from pipeline.types import Frame
from stages import ingest as ingest_stage
from stages import keyframes as keyframes_stage


def _survey_fingerprint(path: Path) -> str:
    """Key of a survey's content: names, sizes and mtimes of its files (cheap, no hashing of video)."""
    items = sorted(
        (str(p.relative_to(path)), p.stat().st_size, int(p.stat().st_mtime))
        for p in path.rglob("*") if p.is_file()
    )
    return stage_key("survey", None, {"files": json.dumps(items)})


def validate_step(ref: SurveyRef, config: FarmmapConfig) -> dict[str, object]:
    """Validate the survey; raise SurveyInvalid with every problem found. Writes nothing."""
    started = time.perf_counter()
    problems = validate_survey(ref.path, config.validate_)
    if problems:
        raise SurveyInvalid(problems)
    return {"problems": 0, "survey": str(ref.path), "fingerprint": _survey_fingerprint(ref.path),
            "seconds": round(time.perf_counter() - started, 3)}


def ingest_step(ref: SurveyRef, config: FarmmapConfig, survey_key: str) -> StageResult:
    """Bring the survey's streams into field ENU and summarise them."""
    work = ref.work()
    key = stage_key("ingest", config.ingest, {"survey": survey_key})
    if (done := work.cached("ingest", key)) is not None:
        return done
    started = time.perf_counter()
    survey = open_survey(ref.path, config.validate_, validate=False)
    track = survey.gnss()
    field = ingest_stage.resolve_field(ref.load_field(), ref.field, track)
    report: dict[str, object] = {"field": field.field, "date": ref.date, "referenced": field.referenced}
    with work.writing("ingest", key, config.ingest) as out:
        (out / "field.json").write_text(field.model_dump_json(indent=2))
        if survey.has_camera:
            times = survey.frame_times()
            write_csv(out / "frames.csv", ["index", "t"], [(i, f"{t:.6f}") for i, t in enumerate(times)])
            report["camera"] = ingest_stage.frames_summary(times)
        if track is not None and field.origin is not None:
            frame = geodesy.LocalFrame(field.origin.lat, field.origin.lon, field.origin.alt)
            enu = ingest_stage.gnss_to_enu(track, frame)
            rows = [(f"{t:.6f}", *(f"{v:.4f}" for v in p), f"{h:.3f}") for t, p, h in zip(enu.t, enu.enu, enu.h_acc_m)]
            write_csv(out / "gnss_enu.csv", ["t", "x", "y", "z", "h_acc_m"], rows)
            report["gnss"] = ingest_stage.gnss_summary(track, config.ingest)
            report["utm_epsg"] = frame.utm_epsg
        if survey.has_lidar:
            index = survey.sweep_times()
            write_csv(out / "sweeps.csv", ["t", "sensor"], [(f"{t:.6f}", s) for t, s in index])
            report["lidar"] = ingest_stage.sweeps_summary(index)
        odo = survey.odometry()
        if odo is not None:
            report["odometry"] = {"samples": int(len(odo.t))}
        if (area := ingest_stage.field_area(field)) is not None:
            report["field_area"] = area
        rig = {name: np.asarray(m.T_base_sensor).tolist() for name, m in survey.rig.sensors.items()}
        (out / "rig.json").write_text(json.dumps(rig, indent=2))
        if survey.calibration is not None:
            cal = survey.calibration
            (out / "calibration.json").write_text(json.dumps(
                {"width": cal.width, "height": cal.height, "K": np.asarray(cal.K).tolist(),
                 "dist": np.asarray(cal.dist).tolist()}, indent=2))
        write_report(out, report, started)
    result = work.result("ingest", key)
    assert result is not None
    return result


def keyframes_step(ref: SurveyRef, config: FarmmapConfig, ingest: StageResult,
                   progress: "callable | None" = None) -> StageResult | None:
    """Select keyframes from the survey video and write them as PNG with keyframes.csv."""
    work = ref.work()
    key = stage_key("keyframes", config.keyframes, {"ingest": ingest.ref})
    if (done := work.cached("keyframes", key)) is not None:
        return done
    survey = open_survey(ref.path, config.validate_, validate=False)
    if not survey.has_camera:
        return None
    started = time.perf_counter()
    total = len(survey.frame_times())
    with work.writing("keyframes", key, config.keyframes) as out:
        images = out / "images"
        images.mkdir()
        seen = {"n": 0}

        def frames():
            for frame in survey.iter_frames():
                seen["n"] += 1
                if progress is not None and seen["n"] % 25 == 0:
                    progress(seen["n"], total)
                yield frame

        def save(frame: Frame) -> None:
            cv2.imwrite(str(images / f"{frame.index:06d}.png"), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))

        sel = keyframes_stage.select_keyframes(frames(), config.keyframes, on_keyframe=save)
        rows = [(f"{i:06d}.png", i, f"{t:.6f}", f"{s:.2f}", f"{p:.2f}")
                for i, t, s, p in zip(sel.indices, sel.times, sel.sharpness, sel.parallax_px)]
        write_csv(out / "keyframes.csv", ["image", "frame", "t", "sharpness", "parallax_px"], rows)
        write_report(out, sel.report(), started)
    return work.result("keyframes", key)
