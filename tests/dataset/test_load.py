import copy
import json
from pathlib import Path

import pytest

from popddl.dataset import load_dataset, load_episode, natural_key
from popddl.diagnostics import PopddlError

AUTHORS = Path(__file__).resolve().parents[3] / "shared" / "reference" / "po_pddl_official" / "example_data"


def good() -> dict:
    return json.loads((AUTHORS / "episode30" / "annotations.json").read_text())


def write(tmp_path: Path, data, name="episode30", raw: str | None = None) -> Path:
    folder = tmp_path / name
    folder.mkdir(parents=True, exist_ok=True)
    text = raw if raw is not None else json.dumps(data, indent=2)
    (folder / "annotations.json").write_text(text)
    return folder


def error_of(path) -> list:
    with pytest.raises(PopddlError) as err:
        load_episode(path)
    return list(err.value.diagnostics)


def test_the_authors_29_files_load():
    data = load_dataset(AUTHORS)
    assert len(data) == 29 and data.num_steps == 103 and data.num_failures == 4
    names = [e.episode_name for e in data]
    assert names == sorted(names, key=natural_key) and names[:3] == ["episode0", "episode1", "episode2"]
    assert names[10] == "episode10"
    assert data.groups()["open_drawers_pick_and_place_constrained"] == 11
    ep = load_episode(AUTHORS / "episode32")
    assert [s.failed for s in ep.steps].count(True) == 2
    assert ep.steps[2].duration_sec == pytest.approx(26.7)


def test_round_trip_of_a_written_episode(tmp_path):
    folder = write(tmp_path, good())
    record = load_episode(folder)
    again = json.loads(record.model_dump_json(exclude_none=False))
    assert load_episode(write(tmp_path / "b", again)) == record


def test_unparsable_json_is_located(tmp_path):
    folder = write(tmp_path, None, raw='{\n  "episode_name": "episode30",\n  "fps": 10,,\n}')
    [d] = error_of(folder)
    assert d.code == "D001" and d.line == 3 and d.file.endswith("episode30/annotations.json")
    assert d.breadcrumb == ("episode30",)


def test_missing_step_index(tmp_path):
    data = good()
    del data["steps"][3]["step_index"]
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D002" and "step_index" in d.message and d.breadcrumb == ("episode30", "step 3")
    assert d.line is not None and d.line > 10


def test_a_step_missing_from_the_sequence(tmp_path):
    data = good()
    del data["steps"][2]
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D003" and "missing step" in d.message
    assert d.breadcrumb == ("episode30", "step 3") and d.expected == "step_index 2"


def test_times_out_of_order(tmp_path):
    data = good()
    data["steps"][2]["end_time_sec"] = data["steps"][2]["start_time_sec"] - 1
    errors = error_of(write(tmp_path, data))
    assert errors[0].code == "D004" and "ends before" in errors[0].message
    assert errors[0].breadcrumb == ("episode30", "step 2")


def test_overlapping_steps(tmp_path):
    data = good()
    data["steps"][4]["start_time_sec"] = data["steps"][3]["start_time_sec"] + 1.0
    errors = error_of(write(tmp_path, data))
    assert any(d.code == "D004" and "overlaps step 3" in d.message
               and d.breadcrumb == ("episode30", "step 4") for d in errors)


def test_unknown_field(tmp_path):
    data = good()
    data["steps"][1]["confidence"] = 0.9
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D002" and "unknown field 'confidence'" in d.message
    assert d.breadcrumb == ("episode30", "step 1")


def test_wrong_field_types(tmp_path):
    data = good()
    data["steps"][2]["start_time_sec"] = "forty"
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D002" and "start_time_sec" in d.message and d.found == "'forty'"
    data = good()
    data["fps"] = "10"
    [d] = error_of(write(tmp_path / "x", data))
    assert d.code == "D002" and d.breadcrumb == ("episode30",)
    data = good()
    data["steps"][1]["visual_state"] = {"open(green_drawer)": 2}
    errors = error_of(write(tmp_path / "y", data))
    assert all(e.code == "D002" for e in errors) and "visual_state" in errors[0].message


def test_episode_level_consistency(tmp_path):
    data = good()
    data["total_duration_sec"] = 50.0
    errors = error_of(write(tmp_path, data))
    assert {e.code for e in errors} == {"D005"}
    data = good()
    data["episode_name"] = "episode31"
    [d] = error_of(write(tmp_path / "n", data))
    assert d.code == "D008"
    data = good()
    data["steps"][0]["action_text"] = "open the yellow drawer on the left"
    [d] = error_of(write(tmp_path / "s0", data))
    assert d.code == "D009" and d.breadcrumb == ("episode30", "step 0")
    data = good()
    data["steps"][2]["action_text"] = None
    [d] = error_of(write(tmp_path / "s2", data))
    assert d.code == "D009" and d.breadcrumb == ("episode30", "step 2")


def with_scene(data: dict) -> dict:
    data["objects"] = {"yellow_drawer": "drawer", "red_block": "block"}
    for step in data["steps"]:
        step["visual_state"] = {"open(yellow_drawer)": 0}
    return data


def test_visual_state_facts_checked(tmp_path):
    data = with_scene(good())
    assert load_episode(write(tmp_path / "ok", data)).has_scene_data
    data["steps"][1]["visual_state"] = {"open(yellow_drawer)": 1, "in(red_block,green_drawer)": None}
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D010" and "green_drawer" in d.message
    data["steps"][1]["visual_state"] = {"open yellow_drawer": 1}
    [d] = error_of(write(tmp_path / "m", data))
    assert d.code == "D010" and d.found == "'open yellow_drawer'"


def test_scene_data_is_all_or_nothing(tmp_path):
    data = with_scene(good())
    data["steps"][3]["visual_state"] = None
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D010" and d.breadcrumb == ("episode30", "step 3") and d.found == "null"
    data = with_scene(good())
    del data["objects"]
    [d] = error_of(write(tmp_path / "o", data))
    assert d.code == "D010" and "no objects map" in d.message and d.breadcrumb == ("episode30",)


def test_non_finite_numbers_are_rejected(tmp_path):
    # json.loads reads NaN and Infinity; a NaN time would pass every order check
    raw = json.dumps(good(), indent=2).replace('"start_time_sec": 0.0', '"start_time_sec": NaN', 1)
    assert "NaN" in raw
    [d] = error_of(write(tmp_path, None, raw=raw))
    assert d.code == "D002" and "finite" in d.message and d.breadcrumb == ("episode30", "step 1")
    data = good()
    data["total_duration_sec"] = float("inf")
    [d] = error_of(write(tmp_path / "i", data))
    assert d.code == "D002" and "total_duration_sec" in d.message


def test_unknown_extra_info_label(tmp_path):
    data = good()
    data["steps"][2]["extra_info"] = "failed"  # would otherwise count as a success
    [d] = error_of(write(tmp_path, data))
    assert d.code == "D012" and d.found == "'failed'" and d.breadcrumb == ("episode30", "step 2")


def test_file_level_problems(tmp_path):
    [d] = error_of(write(tmp_path / "list", None, raw="[1, 2]", name="episode30"))
    assert d.code == "D002" and "one JSON object" in d.message
    [d] = error_of(write(tmp_path / "empty", None, raw=""))
    assert d.code == "D001" and (d.line, d.column) == (1, 1)
    folder = tmp_path / "bytes" / "episode30"
    folder.mkdir(parents=True)
    (folder / "annotations.json").write_bytes(b'{\n  "episode_name": "ep\xff"\n}')
    [d] = error_of(folder)
    assert d.code == "D001" and (d.line, d.column) == (2, 22) and d.found == "byte 0xFF"
    folder = tmp_path / "dir" / "episode30"
    (folder / "annotations.json").mkdir(parents=True)
    [d] = error_of(folder)
    assert d.code == "D006" and d.found == "a folder"


def test_folder_errors(tmp_path):
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path / "missing")
    assert err.value.diagnostics[0].code == "D007"
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path)
    assert err.value.diagnostics[0].code == "D007"
    (tmp_path / "episode1").mkdir()
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path)
    assert err.value.diagnostics[0].code == "D006"
    (tmp_path / "plain.txt").write_text("x")
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path / "plain.txt")
    [d] = err.value.diagnostics
    assert d.code == "D007" and "is a file" in d.message


def test_a_bad_episode_in_a_dataset_names_its_file(tmp_path):
    for k in (0, 1, 2):
        data = copy.deepcopy(good())
        data["episode_name"] = f"episode{k}"
        write(tmp_path, data, name=f"episode{k}")
    (tmp_path / "episode1" / "annotations.json").write_text("[1, 2")
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path)
    d = err.value.diagnostics[0]
    assert d.file.endswith("episode1/annotations.json") and d.code == "D001"


def test_every_bad_episode_is_reported(tmp_path):
    for k in range(4):
        data = copy.deepcopy(good())
        data["episode_name"] = f"episode{k}"
        if k in (1, 3):
            data["steps"][2]["start_time_sec"] = "late"
        write(tmp_path, data, name=f"episode{k}")
    with pytest.raises(PopddlError) as err:
        load_dataset(tmp_path)
    *bad, summary = err.value.diagnostics
    assert [d.breadcrumb for d in bad] == [("episode1", "step 2"), ("episode3", "step 2")]
    assert summary.code == "D007" and summary.found == "2 invalid" and "2 of 4" in summary.message


def test_deeply_nested_json_is_a_located_error(tmp_path):
    # json.loads recurses once per level and would raise RecursionError
    [d] = error_of(write(tmp_path, None, raw="[" * 100_000 + "]" * 100_000))
    assert d.code == "D001" and "nested too deeply" in d.message and d.breadcrumb == ("episode30",)


def test_byte_order_mark_and_crlf_are_accepted(tmp_path):
    text = json.dumps(good(), indent=2).replace("\n", "\r\n")
    folder = tmp_path / "episode30"
    folder.mkdir()
    (folder / "annotations.json").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert load_episode(folder) == load_episode(write(tmp_path / "plain", good()))
