"""Frames for the VLM: sampled per step from episode videos, or read from a frame manifest.

The authors' layout keeps one clip per camera in the episode folder, ``video_<camera>.mp4``
(``head`` and ``wrist`` in the paper), and each step of ``annotations.json`` gives its time
span (``start_time_sec``/``end_time_sec``). For step ``t`` we take ``per_step`` frames evenly
spaced over the span, both ends included; one frame means the end of the span, the scene
the step left behind. Step 0 (the initial observation, which has no span) is the first frame.

The alternative to a video is a frame manifest ``frames_<camera>.json`` in the same folder:
a JSON list with one entry per step (indexed by ``step_index``), each a list of image paths
relative to the manifest. Either way the result is ``{step_index: [Image, ...]}``.

Video is decoded with PyAV (FFmpeg); frames are re-encoded as JPEG or PNG with FFmpeg's own
encoders, so no imaging library is needed.
"""

from __future__ import annotations

import bisect
import json
import math
import os
from fractions import Fraction
from pathlib import Path
from typing import Literal

import numpy as np

from popddl.dataset.schema import EpisodeRecord, StepRecord
from popddl.llm.errors import line_col, llm_error
from popddl.llm.images import Image

ImageFormat = Literal["jpeg", "png"]
# A span may end a little after the last frame (annotations round to 0.1 s; the last frame
# starts one frame period before the end): allow this much beyond the decoded duration.
SPAN_TOLERANCE_SEC = 0.25


def video_path(episode_dir: str | os.PathLike, camera: str) -> Path:
    return Path(episode_dir) / f"video_{camera}.mp4"


def manifest_path(episode_dir: str | os.PathLike, camera: str) -> Path:
    return Path(episode_dir) / f"frames_{camera}.json"


def cameras(episode_dir: str | os.PathLike) -> list[str]:
    """Cameras that have a video or a frame manifest in the episode folder."""
    folder = Path(episode_dir)
    names = {p.stem[len("video_"):] for p in folder.glob("video_*.mp4")}
    names |= {p.stem[len("frames_"):] for p in folder.glob("frames_*.json")}
    return sorted(names)


def sample_times(start: float, end: float, count: int) -> list[float]:
    """``count`` times spread evenly over ``[start, end]``; one time means ``end``."""
    if count < 1:
        raise ValueError("count must be at least 1")
    if count == 1:
        return [end]
    return [float(t) for t in np.linspace(start, end, count)]


class VideoReader:
    """One video file, opened once; :meth:`frames_at` decodes the frames nearest given times."""

    def __init__(self, path: str | os.PathLike):
        import av

        self.path = Path(path)
        if not self.path.is_file():
            raise llm_error(
                "M050", "video file not found", file=str(self.path),
                expected=f"a video named {self.path.name} in the episode folder",
            )
        try:
            self._container = av.open(str(self.path))
        except (av.FFmpegError, OSError) as exc:
            raise self._unreadable(exc) from None
        if not self._container.streams.video:
            self._container.close()
            raise llm_error("M051", "the file has no video stream", file=str(self.path))
        self._stream = self._container.streams.video[0]
        self._keyframes: list[float] | None = None
        self.duration = self._duration()

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._container.close()

    def _unreadable(self, exc: Exception) -> Exception:
        return llm_error("M051", f"cannot decode the video: {exc}", file=str(self.path),
                         expected="an MP4/H.264 (or other FFmpeg-readable) video")

    def _duration(self) -> float:
        stream = self._stream
        if stream.duration is not None and stream.time_base is not None:
            return float(stream.duration * stream.time_base)
        if self._container.duration is not None:
            return self._container.duration / 1_000_000  # av.time_base is microseconds
        raise llm_error("M051", "the video does not state its duration", file=str(self.path))

    def _keyframe_times(self) -> list[float]:
        """Timestamps of the video's keyframes, read from packet headers (no decoding)."""
        if self._keyframes is None:
            times = []
            for packet in self._container.demux(self._stream):
                if packet.is_keyframe and packet.pts is not None:
                    times.append(float(packet.pts * self._stream.time_base))
            self._keyframes = sorted(times)
        return self._keyframes

    def check_span(self, start: float, end: float, *, where: tuple[str, ...] = ()) -> None:
        if not (math.isfinite(start) and math.isfinite(end)) or start < 0 or end < start \
                or end > self.duration + SPAN_TOLERANCE_SEC:
            raise llm_error(
                "M052", "time span outside the video", file=str(self.path), breadcrumb=where,
                expected=f"0 <= start <= end <= {self.duration:.2f} s (the video's length)",
                found=f"start {start:g} s, end {end:g} s",
            )

    def frames_at(
        self,
        times: list[float],
        *,
        image_format: ImageFormat = "jpeg",
        max_side: int | None = 768,
        label: str = "",
    ) -> list[Image]:
        """The frame shown at each time (the last frame starting at or before it), encoded.
        ``max_side`` scales frames down so the longer side is at most that many pixels."""
        import av

        order = sorted(range(len(times)), key=lambda i: times[i])
        chosen: dict[int, Image] = {}
        time_base = self._stream.time_base
        try:
            keyframes = self._keyframe_times()
            decoder = None
            previous = None
            current = None
            for index in order:
                target = times[index]
                # Seeking lands on the last keyframe before the target and decodes from
                # there, so it only pays when that keyframe lies ahead of where the decoder
                # already is; otherwise decoding on is cheaper (clips with long GOPs).
                k = bisect.bisect_right(keyframes, target + 1e-6) - 1
                keyframe = keyframes[k] if k >= 0 else 0.0
                if decoder is None or current is None or current.time is None \
                        or keyframe > current.time + 1e-6:
                    self._container.seek(int(max(0.0, target) / time_base), stream=self._stream,
                                         backward=True, any_frame=False)
                    decoder = self._container.decode(self._stream)
                    previous, current = None, next(decoder, None)
                while current is not None and current.time is not None \
                        and current.time <= target + 1e-6:
                    previous, current = current, next(decoder, None)
                frame = previous if previous is not None else current
                if frame is None:
                    raise llm_error("M051", "no frame could be decoded", file=str(self.path))
                chosen[index] = _encode(frame, image_format, max_side,
                                        f"{label} t={target:.2f}s".strip())
        except av.FFmpegError as exc:
            raise self._unreadable(exc) from None
        return [chosen[i] for i in range(len(times))]


def _encode(frame, image_format: ImageFormat, max_side: int | None, label: str) -> Image:
    import av

    width, height = frame.width, frame.height
    if max_side is not None and max(width, height) > max_side:
        scale = max_side / max(width, height)
        # even sizes: JPEG's 4:2:0 chroma subsampling wants them
        width, height = max(2, int(width * scale) // 2 * 2), max(2, int(height * scale) // 2 * 2)
    codec, pix_fmt, media = {
        "jpeg": ("mjpeg", "yuvj420p", "image/jpeg"),
        "png": ("png", "rgb24", "image/png"),
    }[image_format]
    context = av.CodecContext.create(codec, "w")
    context.width, context.height, context.pix_fmt = width, height, pix_fmt
    context.time_base = Fraction(1, 25)
    if codec == "mjpeg":
        context.options = {"qscale": "3"}
        context.qmin, context.qmax = 2, 5
    image = frame.reformat(width=width, height=height, format=pix_fmt)
    image.pts = None
    packets = list(context.encode(image)) + list(context.encode(None))
    return Image(b"".join(bytes(p) for p in packets), media, label)


def _step_where(episode: EpisodeRecord, step: StepRecord) -> tuple[str, ...]:
    return (f"episode {episode.episode_name}", f"step {step.step_index}")


def frames_from_video(
    episode_dir: str | os.PathLike,
    episode: EpisodeRecord,
    camera: str,
    *,
    per_step: int = 2,
    image_format: ImageFormat = "jpeg",
    max_side: int | None = 768,
) -> dict[int, list[Image]]:
    """``{step_index: frames}`` sampled from ``video_<camera>.mp4`` over each step's span."""
    with VideoReader(video_path(episode_dir, camera)) as video:
        wanted: list[tuple[int, float]] = []
        for step in episode.steps:
            where = _step_where(episode, step)
            if step.start_time_sec is None or step.end_time_sec is None:
                if step.step_index == 0:
                    wanted.append((0, 0.0))  # the initial scene
                    continue
                raise llm_error(
                    "M052", "step has no time span to take frames from",
                    file=str(Path(episode_dir) / "annotations.json"), breadcrumb=where,
                    expected="start_time_sec and end_time_sec", found="null",
                )
            video.check_span(step.start_time_sec, step.end_time_sec, where=where)
            end = min(step.end_time_sec, video.duration)
            start = min(step.start_time_sec, end)
            wanted.extend((step.step_index, t) for t in sample_times(start, end, per_step))
        images = video.frames_at(
            [t for _, t in wanted], image_format=image_format, max_side=max_side,
            label=f"{episode.episode_name} {camera}",
        )
    out: dict[int, list[Image]] = {}
    for (step_index, _), image in zip(wanted, images, strict=True):
        out.setdefault(step_index, []).append(image)
    return out


def frames_from_manifest(
    episode_dir: str | os.PathLike, episode: EpisodeRecord, camera: str
) -> dict[int, list[Image]]:
    """``{step_index: frames}`` from ``frames_<camera>.json``."""
    path = manifest_path(episode_dir, camera)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise llm_error("M053", "frame manifest not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise llm_error("M053", f"cannot read the frame manifest: {exc}", file=str(path)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise llm_error("M053", f"frame manifest is not valid JSON: {exc.msg}", file=str(path),
                        line=exc.lineno, column=exc.colno) from None
    if not isinstance(data, list) or not all(
        isinstance(entry, list) and all(isinstance(p, str) for p in entry) for entry in data
    ):
        raise llm_error(
            "M053", "frame manifest has the wrong shape", file=str(path),
            expected="a JSON list with one list of image paths per step",
            found=type(data).__name__ if not isinstance(data, list) else "a non-list entry",
        )
    out: dict[int, list[Image]] = {}
    for step in episode.steps:
        where = _step_where(episode, step)
        if step.step_index >= len(data) or not data[step.step_index]:
            raise llm_error(
                "M053", "frame manifest has no frames for this step", file=str(path),
                breadcrumb=where, expected=f"at least one image path at index {step.step_index}",
                found=f"{len(data)} entries" if step.step_index >= len(data) else "an empty list",
            )
        images = []
        for name in data[step.step_index]:
            image_path = path.parent / name
            if not image_path.is_file():
                offset = text.find(json.dumps(name))
                at = dict(zip(("line", "column"), line_col(text, offset), strict=True)) \
                    if offset >= 0 else {}
                raise llm_error("M054", f"image file {name!r} not found", file=str(path),
                                breadcrumb=where, **at)
            images.append(Image.from_file(image_path, label=f"{episode.episode_name} {name}"))
        out[step.step_index] = images
    return out


def episode_frames(
    episode_dir: str | os.PathLike,
    episode: EpisodeRecord,
    camera: str,
    *,
    per_step: int = 2,
    image_format: ImageFormat = "jpeg",
    max_side: int | None = 768,
) -> dict[int, list[Image]]:
    """Frames per step for one camera: the manifest if the folder has one, else the video."""
    if manifest_path(episode_dir, camera).is_file():
        return frames_from_manifest(episode_dir, episode, camera)
    if video_path(episode_dir, camera).is_file():
        return frames_from_video(episode_dir, episode, camera, per_step=per_step,
                                 image_format=image_format, max_side=max_side)
    raise llm_error(
        "M050", f"no video or frame manifest for camera {camera!r}", file=str(episode_dir),
        breadcrumb=(f"episode {episode.episode_name}",),
        expected=f"{video_path(episode_dir, camera).name} or {manifest_path(episode_dir, camera).name}",
        found=", ".join(cameras(episode_dir)) or "no camera files",
    )
