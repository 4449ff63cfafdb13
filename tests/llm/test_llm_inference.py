"""Every learning stage on the model, over HTTP against recorded answers (ReplayServer)."""

from __future__ import annotations

import json

import pytest

from popddl.cli import main as popddl_main
from popddl.diagnostics import PopddlError
from popddl.learn import pipeline
from popddl.learn.options import LearnOptions
from popddl.learn.synthetic import generate
from popddl.llm.inference import contradictions
from popddl.llm.recorded import record_correct_answers, text_only_copy
from popddl.llm.stages import ALL_STAGES, LLMBackend
from popddl.llm.testing import Reply

OPTIONS = LearnOptions(domain_name="tabletop")


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """8 episodes (seed 0): two glitched readings of in_front_of make it observable offline."""
    root = tmp_path_factory.mktemp("inference")
    generate(root / "data", episodes=8, seed=0)
    text_only_copy(root / "data", root / "text")
    offline = pipeline.learn(root / "data", root / "offline", OPTIONS)
    assert offline.artifacts["observability"].observables == ["has_dark_liquid", "in_front_of"]
    return root, offline


def learn_on_model(make_client, root, out, **backend_options):
    backend = LLMBackend(make_client(**backend_options.pop("client", {})), stages=ALL_STAGES,
                         **backend_options)
    return pipeline.learn(root / "text", out, OPTIONS, backend=backend), backend


def test_all_stages_on_the_model_learn_the_offline_domain_and_replay_free(
        server, make_client, demos, tmp_path):
    root, offline = demos
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    cache = tmp_path / "cache"
    ours, backend = learn_on_model(make_client, root, tmp_path / "run1",
                                   client={"cache_dir": cache})
    assert ours.domain_text == offline.domain_text
    assert popddl_main(["check", str(tmp_path / "run1" / "domain.pddl")]) == 0
    usage = backend.usage()["stages"]
    steps = sum(len(e.steps) for e in offline.artifacts["grounding"].episodes)
    episodes = len(offline.artifacts["grounding"].episodes)
    assert usage["effects"]["calls"] == steps
    assert usage["initial_state"]["calls"] == episodes
    # one review call per mode with a step to show (the posterior's unseen failure modes
    # have none)
    modes = sum(1 for m in offline.artifacts["operators"].operators for mode in m.modes
                if mode.count)
    assert usage["review"]["calls"] == modes
    assert usage["contradiction_check"]["calls"] == 2
    assert usage["observables"]["calls"] == 1
    looks = sum(s.kind == "perception" for e in offline.artifacts["grounding"].episodes
                for s in e.steps)
    assert usage["active_observation"]["calls"] == looks > 0
    sent = server.request_count
    assert sent == backend.usage()["total"]["calls"]
    # the observability report says what the VLM judged
    stats = {p.predicate: p for p in ours.artifacts["observability"].predicates}
    assert "2 of 2 contradiction(s) confirmed" in stats["in_front_of"].reason
    assert "observable proposed by the model" in stats["in_front_of"].reason

    replay, again = learn_on_model(make_client, root, tmp_path / "run2",
                                   client={"cache_dir": cache, "replay_only": True})
    assert server.request_count == sent
    assert replay.domain_text == ours.domain_text
    total = again.usage()["total"]
    assert total["cache_hits"] == total["calls"] == sent and total["sent_input_tokens"] == 0


def test_frames_before_and_after_a_step_go_to_the_vlm(server, make_client, demos, tmp_path):
    import av
    import numpy as np

    root, offline = demos
    data = tmp_path / "video"
    text_only_copy(root / "data", data)
    for path in sorted(data.glob("*/annotations.json")):
        doc = json.loads(path.read_text())
        for step in doc["steps"]:
            step.pop("scene_description")
        path.write_text(json.dumps(doc))
        with av.open(str(path.parent / "video_head.mp4"), mode="w") as container:
            stream = container.add_stream("libx264", rate=2)
            stream.width, stream.height, stream.pix_fmt = 32, 32, "yuv420p"
            for i in range(int(doc["total_duration_sec"] * 2) + 1):
                frame = av.VideoFrame.from_ndarray(np.full((32, 32, 3), i % 200, np.uint8),
                                                   format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    backend = LLMBackend(make_client(vision_model="local-vlm"), stages=ALL_STAGES,
                         cameras=("head",))
    ours = pipeline.learn(data, tmp_path / "run", OPTIONS, backend=backend)
    assert ours.domain_text == offline.domain_text
    effects = [r for r in server.requests if "The robot carried out step" in r.user_text]
    assert effects and all(r.body["model"] == "local-vlm" for r in effects)
    for request in effects:
        parts = request.body["messages"][1]["content"]
        assert [p["type"] for p in parts] == ["text", "image_url", "image_url"]
        assert "the first 1 show the scene before" in parts[0]["text"]
    looks = [r for r in server.requests if "Partially observable facts it might" in r.user_text]
    assert looks and all(r.body["messages"][1]["content"][1]["type"] == "image_url"
                         for r in looks)


def test_backward_inference_is_repaired_until_it_reaches_the_goal(
        server, make_client, demos, tmp_path):
    root, offline = demos
    ep = offline.artifacts["grounding"].episodes[0]
    traj = offline.artifacts["reconstruction"].episodes[0]
    goal = next(g for g in ep.goal if g.value)
    setters = [k for k, eff in enumerate(traj.effects) if any(x.fact == goal.fact for x in eff)]
    assert setters  # the goal fact is brought about by a step
    # a first answer whose effects undo the goal: the check must send it back
    wrong = {"facts": {f: int(f in traj.initial) for f in traj.facts},
             "revise_effects": [{"step": ep.steps[setters[-1]].index, "fact": goal.fact,
                                 "value": 0}]}
    server.on(f"Episode {ep.name}, instruction", Reply.json(wrong), Reply.json(
        {"facts": {f: int(f in traj.initial) for f in traj.facts},
         "sources": traj.initial_source}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    ours, backend = learn_on_model(make_client, root, tmp_path / "run")
    assert ours.domain_text == offline.domain_text
    repair = [r for r in server.requests if r.body["messages"][-1]["role"] == "user"
              and "goal needs 1" in str(r.body["messages"][-1]["content"])]
    assert len(repair) == 1 and goal.fact in str(repair[0].body["messages"][-1]["content"])
    assert backend.usage()["stages"]["initial_state"]["repairs"] == 1


def test_effects_naming_unknown_facts_are_repaired_then_m030(server, make_client, demos,
                                                              tmp_path):
    root, offline = demos
    ep = offline.artifacts["grounding"].episodes[1]
    s = ep.steps[0]
    marker = f"The robot carried out step {s.index} of episode {ep.name}:"
    server.on(marker, Reply.json({"add": ["floating(pink_cup)"], "delete": []}),
              Reply.text("I think the cup moved."))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    with pytest.raises(PopddlError) as exc:
        learn_on_model(make_client, root, tmp_path / "run", client={"repair_attempts": 1})
    d = exc.value.diagnostics[0]
    assert d.code == "M030" and "'effects'" in d.message
    asked = [r for r in server.requests if marker in r.user_text]
    assert "'floating(pink_cup)' is not a ground fact" in asked[1].body["messages"][-1]["content"]
    assert not (tmp_path / "run" / "domain.pddl").exists()


@pytest.mark.parametrize("failure, code", [
    (Reply.refusal("I won't judge this scene."), "M020"),
    (Reply.json({"verdict": "partially_observable"}).after(3.0), "M010"),
])
def test_refusal_and_timeout_in_a_later_stage(server, make_client, demos, tmp_path, failure,
                                              code):
    root, _ = demos
    server.on("the reconstructed state says", failure)
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    with pytest.raises(PopddlError) as exc:
        learn_on_model(make_client, root, tmp_path / "run",
                       client={"timeout_sec": 0.5, "max_retries": 0})
    assert {d.code for d in exc.value.diagnostics} == {code}
    assert "contradiction_check" in exc.value.diagnostics[0].message


def test_perception_errors_are_not_evidence_of_partial_observability(
        server, make_client, demos, tmp_path):
    root, offline = demos
    server.on("the reconstructed state says", Reply.json(
        {"verdict": "perception_error", "reason": "the cup is plainly in front"}))
    server.on("These predicates were perceived differently", Reply.json({"observables": [
        {"predicate": "has_dark_liquid", "name": "obs_has_dark_liquid"}]}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    ours, _ = learn_on_model(make_client, root, tmp_path / "run")
    obs = ours.artifacts["observability"]
    assert obs.observables == ["has_dark_liquid"]
    stats = {p.predicate: p for p in obs.predicates}
    assert stats["in_front_of"].contradictions == 0
    assert "0 of 2 contradiction(s) confirmed, 2 perception error(s)" in stats["in_front_of"].reason
    # in_front_of is no longer a candidate: the model is not offered it
    asked = next(r for r in server.requests if "These predicates were perceived" in r.user_text)
    assert "- in_front_of" not in asked.user_text and "- has_dark_liquid" in asked.user_text
    assert "obs_in_front_of" not in ours.domain_text and "obs_in_front_of" in offline.domain_text
    assert popddl_main(["check", str(tmp_path / "run" / "domain.pddl")]) == 0


def test_observables_the_model_leaves_out_and_names_it_must_fix(
        server, make_client, demos, tmp_path):
    root, _ = demos
    server.on("These predicates were perceived differently",
              Reply.json({"observables": [{"predicate": "has_dark_liquid", "name": "dark"}]}),
              Reply.json({"observables": [{"predicate": "has_dark_liquid",
                                           "name": "obs_has_dark_liquid"}]}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    ours, backend = learn_on_model(make_client, root, tmp_path / "run")
    obs = ours.artifacts["observability"]
    assert obs.observables == ["has_dark_liquid"]
    reason = {p.predicate: p.reason for p in obs.predicates}["in_front_of"]
    assert "left out by the model" in reason
    asked = [r for r in server.requests if "These predicates were perceived" in r.user_text]
    assert "must be named obs_has_dark_liquid" in asked[1].body["messages"][-1]["content"]
    assert backend.usage()["stages"]["observables"]["repairs"] == 1


def test_vlm_review_revises_a_step_and_rederives_the_operators(
        server, make_client, demos, tmp_path, pick_up_changed_nothing):
    root, offline = demos
    # the first step of a 'pick up' operator: the VLM sees that nothing changed
    sm, k, effect = pick_up_changed_nothing(server, offline)
    assert len(effect) >= 2
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    # the revised trajectory disagrees with readings the recording never saw contradicted
    server.on("the reconstructed state says", Reply.json({"verdict": "reconstruction_error"}))
    ours, _ = learn_on_model(make_client, root, tmp_path / "run")
    revised = ours.artifacts["review"]
    notes = [r for r in revised.revisions if r.kind == "vlm review revised"]
    assert [(r.episode, r.step) for r in notes] == [(sm.episode, sm.step)] * len(effect)
    traj = next(t for t in revised.trajectories if t.name == sm.episode)
    assert traj.effects[k] == []
    # the operator was re-derived: a new mode without any change (not merged away: it is
    # several literals from the others)
    ours_op = next(m for m in revised.operators if m.name == sm.operator)
    theirs_op = next(m for m in offline.artifacts["review"].operators if m.name == sm.operator)
    assert len(ours_op.modes) == len(theirs_op.modes) + 1
    assert any(m.effect == [] and m.count == 1 for m in ours_op.modes)
    assert not [r for r in revised.unresolved if r.kind.startswith("vlm")]
    assert popddl_main(["check", str(tmp_path / "run" / "domain.pddl")]) == 0


def test_vlm_review_that_never_agrees_is_bounded(server, make_client, demos, tmp_path):
    root, offline = demos
    first = offline.artifacts["grounding"].episodes[0]
    # the first step of the first episode represents its mode
    sm = next(sm for sm in offline.artifacts["operators"].step_modes
              if (sm.episode, sm.step) == (first.name, first.steps[0].index))
    fact = "open(green_drawer)"
    server.on(f"is used in step {sm.step} of episode {sm.episode}:", Reply.json(
        {"consistent": False, "mismatches": [
            {"fact": fact, "part": "before", "model_value": 0, "observed_value": 1}]}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    server.on("the reconstructed state says", Reply.json({"verdict": "reconstruction_error"}))
    ours, backend = learn_on_model(make_client, root, tmp_path / "run", review_rounds=2)
    unresolved = [r for r in ours.artifacts["review"].unresolved if r.kind.startswith("vlm")]
    assert [(r.episode, r.step) for r in unresolved] == [(sm.episode, sm.step)]
    assert "after 2 revision round(s)" in unresolved[0].detail
    # revised twice (each checked again), the last disagreement not applied
    notes = [r for r in ours.artifacts["review"].revisions if r.kind == "vlm review revised"]
    assert [(r.episode, r.step) for r in notes] == [(sm.episode, sm.step)] * 2
    # one review call per mode with a step to show (the posterior's unseen failure modes
    # have none)
    modes = sum(1 for m in offline.artifacts["operators"].operators for mode in m.modes
                if mode.count)
    assert modes < backend.usage()["stages"]["review"]["calls"] <= 3 * modes


def test_active_observation_intent_and_outcome(server, make_client, demos, tmp_path):
    root, offline = demos
    grounding = offline.artifacts["grounding"]
    look = next((e, s) for e in grounding.episodes for s in e.steps if s.kind == "perception")
    ep, step = look
    marker = f"in episode {ep.name}, step {step.index}."
    server.on(marker, Reply.json({"fact": "open(green_drawer)", "outcome": "positive"}),
              Reply.json({"fact": f"has_dark_liquid({step.args[0]})", "outcome": "unclear"}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    ours, _ = learn_on_model(make_client, root, tmp_path / "run")
    asked = [r for r in server.requests if marker in r.user_text]
    assert len(asked) == 2
    assert "not one of the listed facts" in asked[1].body["messages"][-1]["content"]
    # the unclear outcome took away one known reading after the look: with fewer than 90%
    # of its looks known, the operator's active rule is no longer estimated
    looks = sum(s.operator == step.operator for e in grounding.episodes for s in e.steps)
    assert (looks - 1) / looks < LearnOptions().known_fraction
    theirs = [r for r in offline.artifacts["observation"].rules
              if r.operator == step.operator and r.kind == "active"]
    assert theirs and not [r for r in ours.artifacts["observation"].rules
                           if r.operator == step.operator and r.kind == "active"]
    assert any(x.startswith(f"{step.operator}/has_dark_liquid: no pattern")
               for x in ours.artifacts["observation"].skipped)
    assert ours.artifacts["observability"].intents[step.operator] == ["has_dark_liquid", "?arg0"]


def test_stage_combinations_are_checked(make_client):
    with pytest.raises(PopddlError, match="effects need LLM backward inference"):
        LLMBackend(make_client(), stages=("effects",))
    with pytest.raises(PopddlError, match="review_rounds"):
        LLMBackend(make_client(), stages=("review",), review_rounds=0)


def test_contradictions_are_found_against_the_reviewed_state(demos):
    _, offline = demos
    found = contradictions(offline.artifacts["grounding"], offline.artifacts["review"])
    assert [f.split("(")[0] for _, _, f, _, _ in found] == ["in_front_of", "in_front_of"]
    trajs = {t.name: t for t in offline.artifacts["review"].trajectories}
    for ep, t, fact, reconstructed, perceived in found:
        visual = ep.initial_visual if t == 0 else ep.steps[t - 1].visual
        assert visual[fact] == perceived != reconstructed
        assert (fact in trajs[ep.name].states[t]) == bool(reconstructed)


def test_llm_learn_command_writes_usage_into_the_report(server, demos, tmp_path, monkeypatch,
                                                        capsys):
    from popddl.llm.cli import main

    from .conftest import TEST_KEY

    root, offline = demos
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    run = tmp_path / "run"
    assert main(["learn", str(root / "text"), "--out", str(run), "--domain-name", "tabletop"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {run / 'domain.pddl'}" in out and "active_observation" in out
    assert (run / "domain.pddl").read_text() == offline.domain_text
    report = json.loads((run / "report.json").read_text())
    usage = report["llm_usage"]
    assert usage == json.loads((run / "llm_usage.json").read_text())
    assert usage["stages_on_model"] == list(ALL_STAGES)
    assert usage["total"]["calls"] == server.request_count
    assert usage["stages"]["effects"]["cost_equivalent_tokens"] > 0
    assert "llm_usage.json" in report["outputs"]
    assert main(["learn", str(root / "text"), "--out", str(tmp_path / "bad"),
                 "--stages", "grounding,efects"]) == 1
    assert "unknown LLM learning stage 'efects'" in capsys.readouterr().err


def test_a_run_resumed_at_the_review_rereads_its_episodes(server, make_client, demos, tmp_path):
    import shutil

    root, offline = demos
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    data = tmp_path / "text"
    shutil.copytree(root / "text", data)
    run = tmp_path / "run"
    cache = {"cache_dir": tmp_path / "cache"}
    backend = LLMBackend(make_client(**cache), stages=ALL_STAGES)
    pipeline.learn(data, run, OPTIONS, backend=backend)
    sent = server.request_count
    again = LLMBackend(make_client(**cache, replay_only=True), stages=ALL_STAGES)
    resumed = pipeline.learn(data, run, OPTIONS, from_stage="review", backend=again)
    assert resumed.domain_text == offline.domain_text and server.request_count == sent
    assert "review" in again.usage()["stages"] and "effects" not in again.usage()["stages"]
    first = next(iter(sorted(data.glob("*/annotations.json"))))
    first.unlink()
    with pytest.raises(PopddlError) as exc:
        pipeline.learn(data, run, OPTIONS, from_stage="review",
                       backend=LLMBackend(make_client(**cache), stages=ALL_STAGES))
    d = exc.value.diagnostics[0]
    assert d.code == "M056" and d.file == str(first)


def test_contradiction_limit_bounds_the_checks_not_the_evidence(server, make_client, demos,
                                                                tmp_path):
    root, _ = demos
    server.on("the reconstructed state says", Reply.json({"verdict": "perception_error"}))
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    ours, backend = learn_on_model(make_client, root, tmp_path / "run", contradiction_limit=1)
    assert backend.usage()["stages"]["contradiction_check"]["calls"] == 1
    stats = {p.predicate: p for p in ours.artifacts["observability"].predicates}
    # one rejected, one unchecked and kept: below the offline threshold (2), but a
    # confirmed contradiction makes the predicate a candidate, and the model proposed it
    assert stats["in_front_of"].contradictions == 1
    assert ours.artifacts["observability"].observables == ["has_dark_liquid", "in_front_of"]
    assert "0 of 1 contradiction(s) confirmed, 1 perception error(s), 0 reconstruction " \
           "error(s), 1 not checked (limit)" in stats["in_front_of"].reason


def test_cost_measurement_prints_a_table_per_stage(capsys):
    from popddl.llm.recorded import main

    assert main(["--episodes", "4", "--seed", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "replay-only rerun 0 requests" in out[0]
    assert out[0].endswith("domain equals the offline backend's: True")
    rows = {line.split(" | ")[0].strip("| "): line for line in out[3:]}
    assert {"concepts", "effects", "initial_state", "review", "total"} <= set(rows)
    calls = [int(line.split(" | ")[1]) for name, line in rows.items() if name != "total"]
    assert int(rows["total"].split(" | ")[1]) == sum(calls)


def test_popddl_learn_backend_llm_uses_the_configured_endpoint(server, demos, tmp_path,
                                                                 monkeypatch):
    """``popddl learn --backend llm`` (the main command) runs every stage on the endpoint
    named by the environment and records the cost in report.json."""
    from .conftest import TEST_KEY

    root, _offline = demos
    record_correct_answers(server, root / "data", OPTIONS, tmp_path / "rec")
    monkeypatch.setenv("POPDDL_LLM_BASE_URL", server.base_url)
    monkeypatch.setenv("POPDDL_LLM_API_KEY", TEST_KEY)
    monkeypatch.setenv("POPDDL_LLM_CACHE_DIR", str(tmp_path / "cache"))
    run = tmp_path / "run"
    rc = popddl_main(["learn", str(root / "text"), "--out", str(run), "--backend", "llm"])
    assert rc == 0
    report = json.loads((run / "report.json").read_text())
    assert report["backend"] == "llm"
    assert report["llm_usage"]["total"]["calls"] >= server.request_count > 0
    assert "has_dark_liquid" in (run / "domain.pddl").read_text()
