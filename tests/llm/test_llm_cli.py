"""``python -m popddl.llm`` commands, run in-process."""

from __future__ import annotations

import json
from pathlib import Path

from popddl.llm.cli import main
from popddl.llm.testing import Reply

from .conftest import TEST_KEY
from .test_llm_video import frame_index, write_video


def write_episode(folder: Path) -> Path:
    """A one-step episode in the authors' layout: step 0 (the initial scene), then 22.9 s."""
    folder.mkdir(parents=True)
    (folder / "annotations.json").write_text(json.dumps({
        "episode_name": folder.name, "fps": 10, "total_frames": 229, "total_duration_sec": 22.9,
        "instruction": "shut the left drawer",
        "steps": [
            {"step_index": 0, "start_time_sec": None, "end_time_sec": None,
             "action_text": None, "extra_info": None},
            {"step_index": 1, "step_name": "manipulation", "task_index": None,
             "start_time_sec": 0.0, "end_time_sec": 22.9,
             "action_text": "close the left drawer", "extra_info": None},
        ],
    }))
    return folder


def test_ping_over_http(server, monkeypatch, capsys):
    server.on("2 + 3", Reply.json({"answer": 5}, usage=(40, 6)))
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_TEXT_MODEL", "local-model")
    assert main(["ping"]) == 0
    out = capsys.readouterr().out
    assert "model local-model" in out and "answer 5 (right)" in out
    assert "40 input + 6 output tokens" in out
    assert main(["config"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out)["api_key"] == "set" and TEST_KEY not in out


def test_ping_error_is_a_diagnostic(server, monkeypatch, capsys):
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", "sk-wrong")
    assert main(["ping"]) == 1
    err = capsys.readouterr().err
    assert "error[M011]" in err and "Traceback" not in err


def test_usage_reads_the_cache(server, make_client, tmp_path, capsys):
    server.on("a", Reply.text("x", usage=(600, 10)))
    server.on("b", Reply.text("y", usage=(60, 5)))
    from popddl.llm.messages import user_message

    client = make_client(cache_dir=tmp_path / "c")
    client.ask_text("concepts", [user_message("a")])
    client.ask_text("goal", [user_message("b")])
    client.ask_text("goal", [user_message("a")])  # same question: one entry, first stage kept
    assert main(["usage", str(tmp_path / "c"), "--json"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert table == {
        "concepts": {"calls": 1, "input_tokens": 600, "output_tokens": 10,
                     "cost_equivalent_tokens": 110.0},
        "goal": {"calls": 1, "input_tokens": 60, "output_tokens": 5,
                 "cost_equivalent_tokens": 15.0},
    }
    assert main(["usage", str(tmp_path / "c")]) == 0
    assert "total" in capsys.readouterr().out


def test_frames_writes_a_manifest_the_reader_accepts(tmp_path, capsys):
    from popddl.dataset.load import load_episode
    from popddl.llm.video import episode_frames

    folder = write_episode(tmp_path / "episode28")
    write_video(folder / "video_head.mp4", frames=23, fps=1)
    out = tmp_path / "out"
    assert main(["frames", str(folder), "--per-step", "2", "--out", str(out)]) == 0
    assert "wrote 3 frames for 2 steps" in capsys.readouterr().out
    assert json.loads((out / "frames_head.json").read_text()) == [
        ["frames_head/step00_0.jpg"], ["frames_head/step01_0.jpg", "frames_head/step01_1.jpg"]]
    per_step = episode_frames(out, load_episode(folder), "head")
    assert [[frame_index(i) for i in per_step[s]] for s in (0, 1)] == [[0], [0, 22]]


def test_frames_span_longer_than_video_writes_nothing(tmp_path, capsys):
    folder = write_episode(tmp_path / "episode28")
    write_video(folder / "video_head.mp4", frames=10, fps=1)
    assert main(["frames", str(folder), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "error[M052]" in err and "episode episode28 > step 1" in err
    assert not (tmp_path / "out").exists()


def test_frames_unwritable_output_is_m055(tmp_path, capsys):
    folder = write_episode(tmp_path / "episode28")
    write_video(folder / "video_head.mp4", frames=23, fps=1)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "frames_head").write_text("a file where the frames folder goes")
    assert main(["frames", str(folder), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "error[M055]" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "frames_head.json").exists()  # no manifest of missing frames
