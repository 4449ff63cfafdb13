"""The prototype LLM backend in the learning pipeline, against recorded answers over HTTP."""

from __future__ import annotations

import pytest

from popddl.cli import main as popddl_main
from popddl.learn import pipeline
from popddl.learn.offline import OfflineBackend
from popddl.learn.options import LearnOptions
from popddl.learn.synthetic import generate
from popddl.llm.stages import LLMBackend
from popddl.llm.testing import Reply


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    generate(root / "data", episodes=6, seed=1)
    from popddl.learn.data import load_episodes

    episodes = load_episodes(root / "data")
    offline = OfflineBackend()
    concepts = offline.concepts(episodes, LearnOptions())
    return root / "data", episodes, concepts, offline.grounding(episodes, concepts, LearnOptions())


def record_answers(server, offline_grounding, *, wrong_first=None):
    """The answers a good model gives: the steps as the offline grounder reads them, and the
    goal as the instruction's positive conditions (a different goal from the offline rule,
    so the test can tell whose goal the pipeline used)."""
    goals = {}
    for ep in offline_grounding.episodes:
        grounding = Reply.json({"steps": [{"index": s.index, "operator": s.operator,
                                           "args": s.args} for s in ep.steps]})
        if ep.name == wrong_first:
            bad = {"steps": [{"index": s.index, "operator": "teleport", "args": s.args}
                             for s in ep.steps]}
            server.on(f"Steps of episode {ep.name}:", Reply.json(bad), grounding)
        else:
            server.on(f"Steps of episode {ep.name}:", grounding)
        goals[ep.name] = [{"fact": g.fact, "value": True} for g in ep.goal if g.value]
        server.on(f"(episode {ep.name})", Reply.json({"goal": goals[ep.name]}))
    return goals


def test_grounding_and_goal_from_the_model(server, make_client, dataset, tmp_path):
    _, episodes, concepts, offline = dataset
    first = offline.episodes[0].name
    goals = record_answers(server, offline, wrong_first=first)
    backend = LLMBackend(make_client(text_model="local-llm"))
    grounding = backend.grounding(episodes, concepts, LearnOptions())
    for ours, theirs in zip(grounding.episodes, offline.episodes, strict=True):
        assert [(s.operator, s.args, s.kind) for s in ours.steps] == \
            [(s.operator, s.args, s.kind) for s in theirs.steps]
        assert [g.model_dump() for g in ours.goal] == goals[ours.name]
        assert "local-llm" in ours.goal_rule
    # the unknown operator went back to the model once, with the reason
    repair = [r for r in server.requests if "teleport" in str(r.body["messages"])]
    assert len(repair) == 1
    assert "no operator named 'teleport'" in repair[0].body["messages"][-1]["content"]
    usage = backend.usage()["stages"]
    assert usage["grounding"]["calls"] == len(episodes) + 1
    assert usage["grounding"]["repairs"] == 1
    assert usage["goal"]["calls"] == len(episodes)


def test_goal_with_unknown_names_exhausts_repairs(server, make_client, dataset):
    _, episodes, concepts, offline = dataset
    name = offline.episodes[1].name
    # the first matching rule answers: this one shadows the good answer recorded below
    server.on(f"(episode {name})",
              Reply.json({"goal": [{"fact": "levitating(pink_cup)", "value": True}]}))
    record_answers(server, offline)
    backend = LLMBackend(make_client(repair_attempts=1))
    from popddl.diagnostics import PopddlError

    with pytest.raises(PopddlError) as exc:
        backend.grounding(episodes, concepts, LearnOptions())
    assert [d.code for d in exc.value.diagnostics] == ["M030"]
    assert "no predicate named 'levitating'" in exc.value.diagnostics[0].found


def test_pipeline_writes_a_checked_domain_and_replays_from_cache(
    server, make_client, dataset, tmp_path, monkeypatch, capsys
):
    data, episodes, _, offline = dataset
    record_answers(server, offline)
    cache = tmp_path / "cache"
    backend = LLMBackend(make_client(cache_dir=cache))
    monkeypatch.setattr(pipeline, "get_backend", lambda name: backend)
    first = pipeline.learn(data, tmp_path / "run1", LearnOptions(backend="llm"))
    assert popddl_main(["check", str(tmp_path / "run1" / "domain.pddl")]) == 0
    sent = server.request_count
    assert sent == 2 * len(episodes)
    goal_of = {e.name: e.goal for e in first.artifacts["grounding"].episodes}
    assert all(g and all(lit.value for lit in g) for g in goal_of.values())

    replay = LLMBackend(make_client(cache_dir=cache, replay_only=True))
    monkeypatch.setattr(pipeline, "get_backend", lambda name: replay)
    second = pipeline.learn(data, tmp_path / "run2", LearnOptions(backend="llm"))
    assert server.request_count == sent  # the rerun cost nothing
    assert second.domain_text == first.domain_text
    total = replay.usage()["total"]
    assert total["cache_hits"] == total["calls"] == 2 * len(episodes)
    assert total["sent_input_tokens"] == 0 and total["input_tokens"] > 0


def test_without_predicates_the_goal_is_not_asked(server, make_client, dataset):
    _, episodes, concepts, offline = dataset
    record_answers(server, offline)
    bare = concepts.model_copy(update={"predicates": []})
    grounding = LLMBackend(make_client()).grounding(episodes, bare, LearnOptions())
    assert [e.goal for e in grounding.episodes] == [e.goal for e in offline.episodes]
    assert all("Steps of episode" in r.user_text for r in server.requests)
    assert server.request_count == len(episodes)


def describe(visual: dict) -> str:
    """A plain scene description of a perceived state (what a VLM describer would write)."""
    seen = [f"{fact} is {'so' if value else 'not so'}" for fact, value in visual.items()
            if value is not None]
    return "; ".join(seen) + "."


def test_whole_chain_from_scene_descriptions_matches_offline(
    server, make_client, dataset, tmp_path, monkeypatch
):
    """Concepts, grounding, goals and visual states all by the model (recorded answers),
    on a copy of the dataset whose steps carry scene descriptions instead of perceived
    states: the learned domain equals the offline backend's on the original data."""
    import json
    import shutil

    data, episodes, concepts, offline = dataset
    text_only = tmp_path / "text_only"
    shutil.copytree(data, text_only)
    visuals = {}
    for path in sorted(text_only.glob("*/annotations.json")):
        doc = json.loads(path.read_text())
        for step in doc["steps"]:
            visual = step.pop("visual_state")
            visuals[(doc["episode_name"], step["step_index"])] = visual
            step["scene_description"] = describe(visual)
        path.write_text(json.dumps(doc, indent=1))

    server.on("Below are robot demonstrations", Reply.json(
        concepts.model_dump(include={"types", "categories", "predicates", "operators"})))
    for (name, index), visual in visuals.items():
        server.on(f"Scene (episode {name}, after step {index}):", Reply.json({"facts": visual}))
    for ep in offline.episodes:
        server.on(f"Steps of episode {ep.name}:", Reply.json(
            {"steps": [{"index": s.index, "operator": s.operator, "args": s.args} for s in ep.steps]}))
        server.on(f"(episode {ep.name})", Reply.json(
            {"goal": [{"fact": g.fact, "value": g.value} for g in ep.goal]}))

    options = LearnOptions(backend="llm", domain_name="tabletop")
    backend = LLMBackend(make_client(cache_dir=tmp_path / "cache"),
                         stages=("concepts", "grounding", "goal", "visual_state"))
    monkeypatch.setattr(pipeline, "get_backend", lambda name: backend)
    ours = pipeline.learn(text_only, tmp_path / "llm_run", options)
    monkeypatch.undo()
    theirs = pipeline.learn(data, tmp_path / "offline_run", LearnOptions(domain_name="tabletop"))
    assert ours.domain_text == theirs.domain_text
    assert popddl_main(["check", str(tmp_path / "llm_run" / "domain.pddl")]) == 0
    usage = backend.usage()["stages"]
    steps = sum(len(rec.steps) for rec, _ in episodes)
    assert usage["concepts"]["calls"] == 1
    assert usage["visual_state"]["calls"] == steps  # step 0 included
    assert usage["grounding"]["calls"] == usage["goal"]["calls"] == len(episodes)
    # the concepts prompt showed the model the scene descriptions
    concepts_request = next(r for r in server.requests if "Below are robot" in r.user_text)
    assert "scene after: " in concepts_request.user_text


def test_stage_names_are_checked(make_client):
    from popddl.diagnostics import PopddlError

    with pytest.raises(PopddlError, match="unknown LLM learning stage 'efects'"):
        LLMBackend(make_client(), stages=("grounding", "efects"))
    with pytest.raises(PopddlError, match="need LLM grounding too"):
        LLMBackend(make_client(), stages=("concepts",))


def test_visual_states_by_the_vlm_from_episode_videos(
    server, make_client, dataset, tmp_path, monkeypatch
):
    """No perceived states and no descriptions, only ``video_head.mp4`` per episode: the
    VLM is shown the frame at the end of each step and the domain again equals offline's."""
    import json
    import shutil

    import av
    import numpy as np

    data, episodes, concepts, offline = dataset
    video_only = tmp_path / "video_only"
    shutil.copytree(data, video_only)
    visuals = {}
    for path in sorted(video_only.glob("*/annotations.json")):
        doc = json.loads(path.read_text())
        for step in doc["steps"]:
            visuals[(doc["episode_name"], step["step_index"])] = step.pop("visual_state")
        path.write_text(json.dumps(doc, indent=1))
        with av.open(str(path.parent / "video_head.mp4"), mode="w") as container:
            stream = container.add_stream("libx264", rate=2)
            stream.width, stream.height, stream.pix_fmt = 32, 32, "yuv420p"
            for i in range(int(doc["total_duration_sec"] * 2) + 1):
                pixels = np.full((32, 32, 3), i % 200, np.uint8)
                for packet in stream.encode(av.VideoFrame.from_ndarray(pixels, format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    server.on("Below are robot demonstrations", Reply.json(
        concepts.model_dump(include={"types", "categories", "predicates", "operators"})))
    for (name, index), visual in visuals.items():
        server.on(f"Scene (episode {name}, after step {index}):", Reply.json({"facts": visual}))
    for ep in offline.episodes:  # the offline goals, so both runs plan for the same goals
        server.on(f"(episode {ep.name})", Reply.json(
            {"goal": [{"fact": g.fact, "value": g.value} for g in ep.goal]}))
    record_answers(server, offline)  # groundings (its goal rules are shadowed by the above)

    backend = LLMBackend(make_client(vision_model="local-vlm"), cameras=("head",),
                         stages=("concepts", "grounding", "goal", "visual_state"))
    monkeypatch.setattr(pipeline, "get_backend", lambda name: backend)
    ours = pipeline.learn(video_only, tmp_path / "llm_run",
                          LearnOptions(backend="llm", domain_name="tabletop"))
    monkeypatch.undo()
    theirs = pipeline.learn(data, tmp_path / "offline_run", LearnOptions(domain_name="tabletop"))
    assert ours.domain_text == theirs.domain_text
    seen = [r for r in server.requests if "Scene (episode" in r.user_text]
    assert len(seen) == sum(len(rec.steps) for rec, _ in episodes)
    for request in seen:
        assert request.body["model"] == "local-vlm"
        parts = request.body["messages"][1]["content"]
        assert [p["type"] for p in parts] == ["text", "image_url"]
        assert parts[1]["image_url"]["url"].startswith("data:image/jpeg;base64,")
        assert "shown in the images (head camera" in parts[0]["text"]


def test_batched_visual_states_cut_calls_and_learn_the_same(
    server, make_client, dataset, tmp_path, monkeypatch
):
    import json
    import shutil

    data, episodes, concepts, offline = dataset
    text_only = tmp_path / "text_only"
    shutil.copytree(data, text_only)
    visuals: dict[str, list] = {}
    for path in sorted(text_only.glob("*/annotations.json")):
        doc = json.loads(path.read_text())
        for step in doc["steps"]:
            visual = step.pop("visual_state")
            visuals.setdefault(doc["episode_name"], []).append((step["step_index"], visual))
            step["scene_description"] = describe(visual)
        path.write_text(json.dumps(doc, indent=1))
    calls = 0
    for name, states in visuals.items():
        for start in range(0, len(states), 3):
            chunk = states[start:start + 3]
            calls += 1
            server.on(f"Scenes of episode {name}:\n\nStep {chunk[0][0]} (", Reply.json(
                {"steps": [{"step": i, "facts": v} for i, v in chunk]}))
    server.on("Below are robot demonstrations", Reply.json(
        concepts.model_dump(include={"types", "categories", "predicates", "operators"})))
    for ep in offline.episodes:
        server.on(f"(episode {ep.name})", Reply.json(
            {"goal": [{"fact": g.fact, "value": g.value} for g in ep.goal]}))
    record_answers(server, offline)

    backend = LLMBackend(make_client(), visual_batch=3,
                         stages=("concepts", "grounding", "goal", "visual_state"))
    monkeypatch.setattr(pipeline, "get_backend", lambda name: backend)
    ours = pipeline.learn(text_only, tmp_path / "run", LearnOptions(backend="llm",
                                                                     domain_name="tabletop"))
    monkeypatch.undo()
    theirs = pipeline.learn(data, tmp_path / "offline", LearnOptions(domain_name="tabletop"))
    assert ours.domain_text == theirs.domain_text
    usage = backend.usage()["stages"]["visual_state"]
    steps = sum(len(rec.steps) for rec, _ in episodes)
    assert usage["calls"] == calls < steps
    batch = next(r for r in server.requests if "Scenes of episode" in r.user_text)
    assert batch.user_text.count("Step ") >= 2
