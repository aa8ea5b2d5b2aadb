"""Foundation benchmark: simulator speed, streaming survey reading, keyframe selection.

Writes <out>/foundation.json. Everything is measured side by side in one run and
reported as ratios:
- `sim_s_per_date` and `sim_realtime_factor` (simulation seconds per second of
  survey) for one default demo date (target: under 120 s per date on 2 cores);
- `validate_vs_decode`: full validation time over a bare PyAV decode of the same
  video (validation reads every stream once, so it should stay near 1x);
- `keyframes_vs_decode`: keyframe selection over bare decoding;
- `peak_rss_mb` beside `frames_in_memory_mb`, the size all decoded frames would
  take if a reader held them: the ratio shows that reading streams.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import av

from pipeline.config import field_config_path, load_config
from pipeline.survey import open_survey, validate_survey
from stages.keyframes import select_keyframes
from pipeline.field import FieldConfig
from stages.simulate import simulate_survey


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default=None, help="config preset (e.g. quick for a smoke run)")
    args = parser.parse_args()
    cfg = load_config(preset=args.preset)
    spec = FieldConfig.from_yaml(field_config_path("demo"))
    date = cfg.simulate.dates[0]
    result: dict[str, object] = {"date": date.isoformat()}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = simulate_survey(spec, cfg.simulate, date, Path(tmp))
        sim_s = time.perf_counter() - t0
        survey = open_survey(path, cfg.validate_, validate=False)
        times = survey.frame_times()
        duration = float(times[-1] - times[0])
        result.update(sim_s_per_date=round(sim_s, 2), survey_duration_s=round(duration, 1),
                      sim_realtime_factor=round(sim_s / duration, 3), frames=int(len(times)),
                      survey_mb=round(sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 2**20, 1))
        video = next((path / "camera").glob("*.mp4"))
        t0 = time.perf_counter()
        with av.open(str(video)) as container:
            n = sum(1 for _ in container.decode(video=0))
        decode_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        problems = validate_survey(path, cfg.validate_)
        validate_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        sel = select_keyframes(survey.iter_frames(), cfg.keyframes)
        keyframes_s = time.perf_counter() - t0
        h, w = cfg.simulate.image_height, cfg.simulate.image_width
        result.update(
            decode_fps=round(n / decode_s, 1), validate_s=round(validate_s, 2), validate_problems=len(problems),
            validate_vs_decode=round(validate_s / decode_s, 2), keyframes=len(sel.indices),
            keyframes_fps=round(sel.n_frames / keyframes_s, 1), keyframes_vs_decode=round(keyframes_s / decode_s, 2),
            frames_in_memory_mb=round(n * h * w * 3 / 2**20, 1), peak_rss_mb=round(_peak_rss_mb(), 1),
        )
    (args.out / "foundation.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
