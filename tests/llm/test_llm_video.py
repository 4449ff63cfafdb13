"""Frames per step from a tiny video made here with PyAV, and from frame manifests."""

from __future__ import annotations

import io
import json

import av
import numpy as np
import pytest

from popddl.dataset.schema import EpisodeRecord
from popddl.diagnostics import PopddlError
from popddl.llm.images import Image
from popddl.llm.video import (
    VideoReader,
    cameras,
    episode_frames,
    frames_from_manifest,
    sample_times,
)

FPS = 5
FRAMES = 25  # 5 s; frame i has brightness 20 + 8 i, so a decoded frame tells its time


def write_video(path, frames=FRAMES, size=(64, 48), fps=FPS):
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = size[0], size[1], "yuv420p"
        stream.options = {"crf": "0"}  # lossless, so a frame's brightness survives decoding
        for i in range(frames):
            pixels = np.full((size[1], size[0], 3), 20 + 8 * i, np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(pixels, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def brightness(image: Image) -> float:
    fmt = {"image/jpeg": "mjpeg", "image/png": "png_pipe"}[image.media_type]
    with av.open(io.BytesIO(image.data), format=fmt) as container:
        frame = next(container.decode(video=0))
    return float(frame.to_ndarray(format="rgb24").mean())


def frame_index(image: Image) -> int:
    return round((brightness(image) - 20) / 8)


def episode(*spans, name="episode3"):
    steps = [{"step_index": 0}]
    steps += [{"step_index": i + 1, "step_name": "manipulation", "start_time_sec": s,
               "end_time_sec": e, "action_text": f"step {i + 1}"} for i, (s, e) in enumerate(spans)]
    return EpisodeRecord.model_validate(
        {"episode_name": name, "fps": FPS, "total_duration_sec": 5.0,
         "instruction": "tidy up", "steps": steps}, strict=False)


@pytest.fixture(scope="module")
def episode_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("episode3")
    write_video(folder / "video_head.mp4")
    return folder


def test_sample_times():
    assert sample_times(1.0, 3.0, 3) == [1.0, 2.0, 3.0]
    assert sample_times(1.0, 3.0, 1) == [3.0]  # the scene the step left behind


def test_frames_per_step_follow_the_spans(episode_dir):
    ep = episode((0.0, 2.0), (2.0, 5.0))
    frames = episode_frames(episode_dir, ep, "head", per_step=3, max_side=None)
    assert sorted(frames) == [0, 1, 2]
    assert [frame_index(f) for f in frames[0]] == [0]
    assert [frame_index(f) for f in frames[1]] == [0, 5, 10]
    # 3.5 s shows frame 17 (3.4 s); the span's end (5.0 s) is past the last frame (4.8 s)
    assert [frame_index(f) for f in frames[2]] == [10, 17, 24]
    image = frames[1][1]
    assert image.media_type == "image/jpeg" and image.data.startswith(b"\xff\xd8\xff")
    assert image.label == "episode3 head t=1.00s"


def test_png_and_downscaling(tmp_path):
    write_video(tmp_path / "video_wrist.mp4", frames=10, size=(320, 240))
    with VideoReader(tmp_path / "video_wrist.mp4") as video:
        (image,) = video.frames_at([0.6], image_format="png", max_side=100)
    assert image.media_type == "image/png" and frame_index(image) == 3
    with av.open(io.BytesIO(image.data), format="png_pipe") as c:
        frame = next(c.decode(video=0))
    assert (frame.width, frame.height) == (100, 74)


def test_out_of_order_and_far_apart_times(episode_dir):
    with VideoReader(episode_dir / "video_head.mp4") as video:
        images = video.frames_at([4.5, 0.3, 4.6, 0.0, 2.0], max_side=None)
    assert [frame_index(i) for i in images] == [22, 1, 23, 0, 10]


def test_span_outside_the_video_is_m052(episode_dir):
    with pytest.raises(PopddlError) as exc:
        episode_frames(episode_dir, episode((0.0, 2.0), (2.0, 9.5)), "head")
    d = exc.value.diagnostics[0]
    assert d.code == "M052" and d.breadcrumb == ("episode episode3", "step 2")
    assert "9.5" in d.found and "5.00" in d.expected


def test_step_without_span_is_m052(episode_dir):
    ep = episode((0.0, 2.0))
    ep = ep.model_copy(update={"steps": [*ep.steps, ep.steps[0].model_copy(update={"step_index": 2})]})
    with pytest.raises(PopddlError) as exc:
        episode_frames(episode_dir, ep, "head")
    assert exc.value.diagnostics[0].code == "M052"
    assert exc.value.diagnostics[0].breadcrumb[-1] == "step 2"


def test_missing_and_corrupt_video(tmp_path):
    with pytest.raises(PopddlError) as exc:
        episode_frames(tmp_path, episode((0.0, 1.0)), "head")
    assert exc.value.diagnostics[0].code == "M050"
    (tmp_path / "video_head.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 4)
    with pytest.raises(PopddlError) as exc:
        episode_frames(tmp_path, episode((0.0, 1.0)), "head")
    assert exc.value.diagnostics[0].code == "M051"
    assert exc.value.diagnostics[0].file.endswith("video_head.mp4")


def test_frame_manifest(tmp_path, episode_dir):
    with VideoReader(episode_dir / "video_head.mp4") as video:
        jpegs = video.frames_at([0.0, 1.0, 2.0], max_side=None)
    for i, image in enumerate(jpegs):
        (tmp_path / f"f{i}.jpg").write_bytes(image.data)
    (tmp_path / "frames_wrist.json").write_text(json.dumps([["f0.jpg"], ["f1.jpg", "f2.jpg"]]))
    assert cameras(tmp_path) == ["wrist"]
    frames = episode_frames(tmp_path, episode((0.0, 2.0)), "wrist")
    assert [[frame_index(i) for i in frames[s]] for s in (0, 1)] == [[0], [5, 10]]


def test_manifest_errors_are_located(tmp_path):
    (tmp_path / "f0.jpg").write_bytes(b"\xff\xd8\xff\xe0 tiny")
    (tmp_path / "frames_head.json").write_text('[\n  ["f0.jpg"],\n  ["f0.jpg", "gone.jpg"]\n]')
    with pytest.raises(PopddlError) as exc:
        frames_from_manifest(tmp_path, episode((0.0, 2.0)), "head")
    d = exc.value.diagnostics[0]
    assert (d.code, d.line, d.column) == ("M054", 3, 14)
    assert d.breadcrumb == ("episode episode3", "step 1")
    (tmp_path / "frames_head.json").write_text('[["f0.jpg"]]')
    with pytest.raises(PopddlError) as exc:
        frames_from_manifest(tmp_path, episode((0.0, 2.0)), "head")
    assert exc.value.diagnostics[0].code == "M053" and "index 1" in exc.value.diagnostics[0].expected
    (tmp_path / "frames_head.json").write_text('[["f0.jpg"],\n ["f0.jpg",]]')
    with pytest.raises(PopddlError) as exc:
        frames_from_manifest(tmp_path, episode((0.0, 2.0)), "head")
    assert (exc.value.diagnostics[0].code, exc.value.diagnostics[0].line) == ("M053", 2)
    (tmp_path / "frames_head.json").write_text('{"0": ["f0.jpg"]}')
    with pytest.raises(PopddlError, match="wrong shape"):
        frames_from_manifest(tmp_path, episode((0.0, 2.0)), "head")


def test_image_from_file_checks_bytes(tmp_path):
    (tmp_path / "fake.jpg").write_text("not an image")
    with pytest.raises(PopddlError) as exc:
        Image.from_file(tmp_path / "fake.jpg")
    assert exc.value.diagnostics[0].code == "M054"
    with pytest.raises(PopddlError) as exc:
        Image.from_file(tmp_path / "absent.png")
    assert exc.value.diagnostics[0].code == "M054"
