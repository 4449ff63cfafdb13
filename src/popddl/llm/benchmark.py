"""Speed figures for the LLM layer: ``python -m popddl.llm.benchmark``.

Prints three figures: the client's own overhead per answer read from the cache, round trips
per second to the local replay server (real HTTP on loopback) at concurrency 1 and 4, and
frame sampling from an H.264 clip written on the spot with PyAV. Nothing leaves the machine.
Figures depend on the machine and its load; they are for comparing changes, not for tests.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

import numpy as np


def _client(server, cache_dir, concurrency=4):
    from popddl.llm.client import LLMClient
    from popddl.llm.config import LLMConfig

    return LLMClient(LLMConfig(base_url=server.base_url, timeout_sec=30, max_retries=0,
                               max_concurrency=concurrency, cache_dir=cache_dir))


def bench_calls(n: int) -> None:
    from popddl.llm.messages import user_message
    from popddl.llm.testing import ReplayServer, Reply

    with tempfile.TemporaryDirectory() as tmp, ReplayServer(fallback=Reply.text("ok")) as server:
        for concurrency in (1, 4):
            client = _client(server, None, concurrency)
            client.ask_text("warm", [user_message("warm up")])  # SDK import, connection
            start = time.perf_counter()
            client.map(lambda i, c=client: c.ask_text("b", [user_message(f"q{i}")]), range(n))
            elapsed = time.perf_counter() - start
            print(f"HTTP round trips, concurrency {concurrency}: {n / elapsed:8.0f} /s "
                  f"({1000 * elapsed / n:.2f} ms each)")
        client = _client(server, Path(tmp) / "cache")
        prompts = [[user_message(f"cached question {i} " + "x" * 2000)] for i in range(n)]
        for p in prompts:
            client.ask_text("fill", p)
        start = time.perf_counter()
        for p in prompts:
            client.ask_text("hit", p)
        elapsed = time.perf_counter() - start
        print(f"cache hits (2 kB prompts):          {n / elapsed:8.0f} /s "
              f"({1000 * elapsed / n:.2f} ms each)")


def bench_frames(seconds: float, width: int, height: int, gop: int | None) -> None:
    import av

    from popddl.dataset.schema import EpisodeRecord
    from popddl.llm.video import frames_from_video

    fps = 10
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        with av.open(str(folder / "video_head.mp4"), mode="w") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            if gop is not None:
                stream.options = {"g": str(gop)}
            rng = np.random.default_rng(0)  # textured frames, so the decoder has real work
            base = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            for i in range(int(seconds * fps)):
                frame = av.VideoFrame.from_ndarray(np.roll(base, i, axis=1), format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        spans = np.linspace(0.0, seconds, 6)
        steps = [{"step_index": 0}] + [
            {"step_index": k + 1, "start_time_sec": float(a), "end_time_sec": float(b),
             "action_text": f"step {k + 1}"}
            for k, (a, b) in enumerate(itertools.pairwise(spans))
        ]
        record = EpisodeRecord.model_validate(
            {"episode_name": "bench", "fps": fps, "total_duration_sec": seconds,
             "instruction": "x", "steps": steps}, strict=False)
        for per_step in (1, 3):
            start = time.perf_counter()
            frames = frames_from_video(folder, record, "head", per_step=per_step)
            elapsed = time.perf_counter() - start
            count = sum(len(v) for v in frames.values())
            gop_text = f"keyframe every {gop / fps:g} s" if gop else "x264 default keyframes"
            print(f"frames from a {seconds:g} s {width}x{height} clip ({gop_text}), {per_step}/step: "
                  f"{count} frames in {elapsed:.2f} s ({1000 * elapsed / count:.0f} ms each)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args(argv)
    bench_calls(args.calls)
    for gop in (None, 20):
        bench_frames(args.seconds, 640, 480, gop)


if __name__ == "__main__":
    main()
