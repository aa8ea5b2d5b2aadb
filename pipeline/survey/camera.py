"""Camera readers: a video with its `frame,t` table (PyAV), or an image folder with `file,t`.

Videos are decoded streaming, one frame at a time (PyAV `container.decode`),
so a survey of hours never sits in memory. `camera.time_offset_s` is added to
every timestamp here, so every consumer sees corrected times. Several videos in
camera/ are one stream, in name order, with one running frame index.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.survey.layout import IMAGE_SUFFIXES, CameraLayout
from pipeline.survey.problems import Problems
from pipeline.survey.tables import check_increasing, read_table, resolve_listed
from pipeline.types import Calibration, Frame


@dataclass
class _Clip:
    video: Path
    csv: Path
    t: NDArray[np.float64]  # (n,) offset applied
    first_index: int  # global index of its frame 0
    ok: bool  # its table was read


class VideoCamera:
    """camera/<name>.mp4|.avi|.mkv + <name>.csv (header frame,t)."""

    format = "video"

    def __init__(self, layout: CameraLayout, time_offset_s: float) -> None:
        self.layout = layout
        self.offset = time_offset_s

    def _clips(self, problems: Problems) -> list[_Clip]:
        clips: list[_Clip] = []
        index = 0
        last: float | None = None
        for video, csv in self.layout.videos:
            if not csv.exists():
                problems.add(csv, None, f"missing file: video {video.name} needs {csv.name} (header frame,t)")
            table = read_table(csv, {"frame": "int", "t": "float"}, problems) if csv.exists() else None
            if table is None:
                t = np.zeros(0)
            else:
                frame = table.ints["frame"]
                wrong = np.flatnonzero(frame != np.arange(len(frame)))
                if wrong.size:
                    i = int(wrong[0])
                    problems.add(csv, table.where(i), f"frame {frame[i]} where frame {i} was expected: rows must list frames 0,1,2,... in order")
                check_increasing(table, "t", problems, after=last)
                t = table.floats["t"] + self.offset
            clips.append(_Clip(video, csv, t, index, table is not None))
            index += len(t)
            last = float(t[-1] - self.offset) if len(t) else last
        return clips

    def times(self, problems: Problems) -> NDArray[np.float64]:
        clips = self._clips(problems)
        return np.concatenate([c.t for c in clips]) if clips else np.zeros(0)  # (N,)

    def iter_frames(
        self,
        problems: Problems,
        indices: Iterable[int] | None = None,
        calibration: Calibration | None = None,
        decode: bool = True,
    ) -> Iterator[Frame]:
        """Decode every frame once, reporting the rules; yield the frames asked for.

        decode=False only checks (validation): frames are decoded but never converted to RGB.
        """
        import av  # PyAV: FFmpeg bindings

        wanted = None if indices is None else set(int(i) for i in indices)
        last_wanted = max(wanted) if wanted else -1
        clips = self._clips(problems)
        total = sum(len(c.t) for c in clips)
        for i in sorted(wanted or ()):
            if not 0 <= i < total:
                problems.add(self.layout.dir, f"frame {i}", f"frame {i} asked for, but the camera has {total} frames")
        index = 0
        for clip in clips:
            n_rows = len(clip.t)
            decoded = 0
            if wanted is not None and index > last_wanted:
                return
            try:
                container = av.open(str(clip.video))
            except Exception as exc:  # FFmpeg raises many kinds; all mean "cannot be read"
                problems.add(clip.video, "frame 0", f"cannot open video (truncated or corrupt?): {exc}")
                index += n_rows
                continue
            with container:
                if not container.streams.video:
                    problems.add(clip.video, None, "file has no video stream")
                    index += n_rows
                    continue
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                header_frames = int(stream.frames or 0)
                size = (stream.codec_context.width, stream.codec_context.height)
                size_ok = self._check_size(clip.video, "frame 0", size, calibration, problems)
                stopped = False
                try:
                    for vf in container.decode(stream):
                        k = decoded
                        decoded += 1
                        if size_ok and (vf.width, vf.height) != size:
                            size_ok = self._check_size(clip.video, f"frame {k}", (vf.width, vf.height), calibration, problems)
                        if k >= n_rows:
                            if decode and clip.ok:  # a reader stops here; validation reports once below
                                problems.add(clip.csv, f"frame {k}", f"frame {k} of {clip.video.name} has no timestamp in {clip.csv.name} ({n_rows} rows)")
                            continue
                        g = clip.first_index + k
                        if wanted is not None and g > last_wanted:
                            break
                        if decode and (wanted is None or g in wanted):
                            rgb = np.asarray(vf.to_ndarray(format="rgb24"), dtype=np.uint8)  # (H, W, 3), no copy
                            yield Frame(g, float(clip.t[k]), f"{clip.video.name}:{k}", rgb)
                except av.error.FFmpegError as exc:
                    stopped = True
                    problems.add(clip.video, f"frame {decoded}", f"decoding stopped at frame {decoded}: {exc} (truncated or corrupt video)")
                if wanted is not None and index + decoded > last_wanted:
                    return
                if not stopped and header_frames and decoded < header_frames:
                    stopped = True
                    problems.add(clip.video, f"frame {decoded}", f"video ends after {decoded} frames but its header says {header_frames}: truncated or corrupt")
                if decoded > n_rows and clip.ok and not decode:
                    problems.add(clip.csv, f"frame {n_rows}", f"{clip.video.name} has {decoded} frames but {clip.csv.name} has timestamps for {n_rows}: frames {n_rows}..{decoded - 1} have none")
                elif decoded < n_rows and clip.ok and not stopped:
                    problems.add(clip.video, f"frame {decoded}", f"video has {decoded} frames but {clip.csv.name} has {n_rows} rows: truncated video or wrong table")
            index += n_rows

    @staticmethod
    def _check_size(video: Path, where: str, size: tuple[int, int], cal: Calibration | None, problems: Problems) -> bool:
        if cal is None or size == (cal.width, cal.height):
            return True
        problems.add(video, where, f"video is {size[0]}x{size[1]} but calibration.yaml says {cal.width}x{cal.height}")
        return False


class ImageFolderCamera:
    """camera/frames/*.jpg|*.png + frames.csv (header file,t)."""

    format = "image-folder"

    def __init__(self, layout: CameraLayout, time_offset_s: float) -> None:
        assert layout.frames_dir is not None and layout.frames_csv is not None
        self.layout = layout
        self.frames_dir: Path = layout.frames_dir
        self.frames_csv: Path = layout.frames_csv
        self.offset = time_offset_s

    def listing(self, problems: Problems) -> list[tuple[Path, float]]:
        """(image path, t with offset) of every row of frames.csv, in order; rules reported."""
        table = read_table(self.frames_csv, {"file": "str", "t": "float"}, problems)
        if table is None:
            return []
        check_increasing(table, "t", problems)
        out: list[tuple[Path, float]] = []
        seen: set[Path] = set()
        for i, (name, t) in enumerate(zip(table.strs["file"], table.floats["t"])):
            assert name is not None
            path = resolve_listed(self.frames_dir, self.frames_csv.parent, name)
            if not path.is_file():
                problems.add(self.frames_csv, table.where(i), f"image {name} is listed but {path} does not exist")
            elif path.suffix.lower() not in IMAGE_SUFFIXES:
                problems.add(self.frames_csv, table.where(i), f"{name} is not a .jpg or .png image")
            elif path.resolve() in seen:
                problems.add(self.frames_csv, table.where(i), f"image {name} is listed twice")
            else:
                seen.add(path.resolve())
            out.append((path, float(t) + self.offset))
        unlisted = [p for p in sorted(self.frames_dir.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.resolve() not in seen]
        if unlisted:
            more = f" ({len(unlisted)} images of frames/ are not listed)" if len(unlisted) > 1 else ""
            problems.add(unlisted[0], None, f"image has no timestamp: it is not listed in {self.frames_csv.name}{more}")
        return out

    def times(self, problems: Problems) -> NDArray[np.float64]:
        return np.asarray([t for _, t in self.listing(problems)], dtype=np.float64)  # (N,)

    def iter_frames(
        self,
        problems: Problems,
        indices: Iterable[int] | None = None,
        calibration: Calibration | None = None,
        decode: bool = True,
    ) -> Iterator[Frame]:
        from PIL import Image

        listing = self.listing(problems)
        order = range(len(listing)) if indices is None else sorted(set(int(i) for i in indices))
        mismatched = 0
        for i in order:
            if not 0 <= i < len(listing):
                problems.add(self.layout.dir, f"frame {i}", f"frame {i} asked for, but the camera has {len(listing)} frames")
                continue
            path, t = listing[i]
            if not path.is_file():
                continue  # reported by listing()
            try:
                with Image.open(path) as im:
                    size = im.size
                    im.load()  # a full decode: a truncated JPEG fails here, not later
                    rgb = np.asarray(im.convert("RGB"), dtype=np.uint8) if decode else None
            except (OSError, ValueError) as exc:
                problems.add(path, f"frame {i}", f"cannot decode image: {exc}")
                continue
            if calibration is not None and size != (calibration.width, calibration.height):
                if not mismatched:
                    problems.add(path, f"frame {i}", f"image is {size[0]}x{size[1]} but calibration.yaml says {calibration.width}x{calibration.height}")
                mismatched += 1
                continue
            if rgb is not None:
                yield Frame(i, t, path.name, rgb)
        if mismatched > 1:
            problems.add(self.frames_dir, None, f"{mismatched} images do not match the calibration size")
