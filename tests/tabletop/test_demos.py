import json
from pathlib import Path

import pytest

from popddl.cli import main
from popddl.dataset import load_dataset
from popddl.diagnostics import PopddlError
from popddl.tabletop.demos import GROUPS, generate_dataset, replay_episode
from popddl.tabletop.skills import parse_action_text


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "data"
    generate_dataset(out, seed=11)
    return out, load_dataset(out)


def test_groups_counts_and_steps(dataset):
    _, data = dataset
    assert len(data) == 29
    assert data.groups() == dict(GROUPS)
    assert 95 <= data.num_steps <= 125
    assert data.num_failures >= 1
    for episode in data:
        assert episode.objects is not None and episode.has_scene_data
        first = episode.steps[0]
        assert first.step_index == 0 and first.action_text is None
        assert first.visual_state and first.scene_description


def test_times_are_contiguous_and_totals_consistent(dataset):
    _, data = dataset
    for episode in data:
        clock = 0.0
        for step in episode.steps[1:]:
            assert step.start_time_sec == pytest.approx(clock)
            assert step.end_time_sec > step.start_time_sec
            clock = step.end_time_sec
        assert episode.total_duration_sec == pytest.approx(clock)
        assert episode.total_frames == round(clock * episode.fps)


def test_failures_are_followed_by_a_retry(dataset):
    _, data = dataset
    for episode in data:
        steps = episode.steps[1:]
        for i, step in enumerate(steps):
            if step.failed and i + 1 < len(steps):
                assert steps[i + 1].action_text == step.action_text
            assert step.step_name == ("observe" if step.action_text.startswith("look") else "manipulation")
            parse_action_text(step.action_text)


def test_block_pick_failures_happen_in_the_left_drawer_most():
    # over many seeds, left-drawer block picks fail about 4 in 11
    from popddl.tabletop.demos import record_episode

    left = [0, 0]
    for seed in range(12):
        for index in range(16, 27):
            for step in record_episode(seed, index).data["steps"][1:]:
                if step["action_text"].startswith("pick up") and "in the yellow drawer" in step["action_text"]:
                    left[0] += 1
                    left[1] += step["extra_info"] == "failure"
    assert 0.25 < left[1] / left[0] < 0.48


def test_every_demonstration_replays(dataset):
    _, data = dataset
    for index, episode in enumerate(data):
        assert replay_episode(episode, 11, index) == []
    # and a different seed does not
    assert replay_episode(data.episodes[0], 12, 0) != []


def test_same_seed_byte_identical(tmp_path, dataset):
    out, _ = dataset
    again = tmp_path / "again"
    generate_dataset(again, seed=11)
    for k in range(29):
        a = (out / f"episode{k}" / "annotations.json").read_bytes()
        assert a == (again / f"episode{k}" / "annotations.json").read_bytes()
    other = tmp_path / "other"
    generate_dataset(other, seed=12)
    assert any((out / f"episode{k}" / "annotations.json").read_bytes()
               != (other / f"episode{k}" / "annotations.json").read_bytes() for k in range(29))


def test_scale_and_rewrite(tmp_path):
    out = tmp_path / "scaled"
    assert generate_dataset(out, seed=1, scale=3) == 87
    data = load_dataset(out)
    assert len(data) == 87 and data.episodes[-1].episode_name == "episode86"
    assert data.groups()["open_drawers_pick_and_place_constrained"] == 33
    # regenerating a smaller dataset in the same folder leaves exactly the new one
    assert generate_dataset(out, seed=1, scale=1) == 29
    assert len(load_dataset(out)) == 29
    assert not list(tmp_path.rglob("*.tmp"))


def test_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(PopddlError) as err:
        generate_dataset(tmp_path, seed=0)
    assert err.value.diagnostics[0].code == "D011"
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert not (tmp_path / "episode0").exists()


def test_cli_generate_validate_replay(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["demos", "generate", "--out", str(out), "--seed", "4"]) == 0
    assert "wrote 29 episodes" in capsys.readouterr().out
    assert main(["demos", "validate", str(out)]) == 0
    text = capsys.readouterr().out
    assert "29 episodes" in text and "close_drawer_constrained: 2" in text
    assert main(["demos", "replay", str(out), "--seed", "4"]) == 0
    assert main(["demos", "replay", str(out), "--seed", "5"]) == 1
    assert "B406" in capsys.readouterr().err
    # a scale of 0 is refused when the command line is read (usage error), before any work
    assert main(["demos", "generate", "--out", str(out), "--scale", "0"]) == 2
    assert "--scale" in capsys.readouterr().err
    bad = tmp_path / "bad"
    (bad / "episode0").mkdir(parents=True)
    (bad / "episode0" / "annotations.json").write_text("{")
    assert main(["demos", "validate", str(bad)]) == 1
    assert "D001" in capsys.readouterr().err


def test_episode_json_layout(dataset):
    out, _ = dataset
    data = json.loads((out / "episode0" / "annotations.json").read_text())
    assert list(data) == ["episode_name", "task_group", "fps", "total_frames",
                          "total_duration_sec", "instruction", "objects", "steps"]
    assert data["instruction"].startswith("push the black box to the yellow drawer on the left")
    assert list(data["steps"][1]) == ["step_index", "step_name", "task_index", "start_time_sec",
                                      "end_time_sec", "action_text", "extra_info", "visual_state",
                                      "scene_description"]


def test_generate_into_an_impossible_folder_is_located(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["demos", "generate", "--out", str(blocker / "data")]) == 1
    err = capsys.readouterr().err
    assert "D011" in err and "cannot write the dataset" in err and str(blocker) in err
    assert "Traceback" not in err and blocker.read_text() == "x"


def test_replay_says_what_differs_and_why(tmp_path, capsys):
    out = tmp_path / "data"
    generate_dataset(out, seed=3, scale=0.1)  # 3 episodes
    assert main(["demos", "replay", str(out), "--seed", "4"]) == 1
    err = capsys.readouterr().err
    assert "recorded" in err and "replayed" in err  # which value came from where
    assert "3 of 3 episodes do not replay with seed 4" in err
    # an edited action text the world cannot run is located in its file
    path = out / "episode1" / "annotations.json"
    data = json.loads(path.read_text())
    data["steps"][1]["action_text"] = "juggle the pink cup"
    path.write_text(json.dumps(data))
    assert main(["demos", "replay", str(out), "--seed", "3"]) == 1
    err = capsys.readouterr().err
    assert f"{path}: error[R402]" in err and "1 of 3 episodes do not replay" in err


def test_replay_refuses_a_dataset_it_did_not_generate(capsys):
    authors = str(Path(__file__).resolve().parents[3] / "shared" / "reference" / "po_pddl_official" / "example_data")
    assert main(["demos", "replay", authors]) == 1
    err = capsys.readouterr().err
    assert "29 of 29 episodes are not from popddl demos generate" in err and "B406" not in err


def test_scale_and_seed_out_of_range(tmp_path, capsys):
    out = tmp_path / "data"
    for scale in ("inf", "nan", "-2"):  # refused when parsed: a usage error naming --scale
        assert main(["demos", "generate", "--out", str(out), "--scale", scale]) == 2
        assert "--scale" in capsys.readouterr().err
    assert main(["demos", "generate", "--out", str(out), "--seed", "-1"]) == 2
    assert main(["demos", "replay", str(out), "--seed", "-1"]) == 2
    assert "--seed" in capsys.readouterr().err
    for scale in (float("inf"), float("nan"), -2.0):  # the library checks it as well
        with pytest.raises(PopddlError) as err:
            generate_dataset(out, scale=scale)
        assert err.value.diagnostics[0].code == "B404"
    with pytest.raises(PopddlError) as err:
        generate_dataset(out, seed=-1)
    assert err.value.diagnostics[0].code == "B407"
    assert not out.exists()  # refused before anything was written
