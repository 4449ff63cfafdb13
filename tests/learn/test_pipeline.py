"""The whole pipeline: run directory, resume, extend, text-only data, variants, the CLI."""

from __future__ import annotations

import json

import pytest

from popddl.cli import main
from popddl.diagnostics import PopddlError
from popddl.lang import check, parse_file
from popddl.learn import STAGES, LearnOptions, learn, learn_dataset
from popddl.learn.analyze import compare

from .conftest import AUTHORS, AUTHORS_DOMAIN, cup_then_drawer


def action(domain, name):
    return next(a for a in domain.actions if a.name == name)


def text_of(node) -> str:
    from popddl.lang import write

    return write(node)


# ---------------------------------------------------------------------------------------
# the 29 simulated demonstrations


def test_learned_domain_passes_check_and_has_the_papers_structure(learned_29):
    domain = parse_file(learned_29.domain_path).domains[0]
    assert not [d for d in check(domain) if d.is_error]
    # the inter-action constraints
    for side in ("left", "right"):
        pre = text_of(action(domain, f"open_object_on_{side}").precondition)
        assert "(forall (?v - cup) (not (in_front_of ?v ?arg0)))" in pre
    place = text_of(action(domain, "place_object_on_top_of_object_on_right").precondition)
    assert "(forall (?v - box) (not (on_top_of ?v ?arg1)))" in place
    # stochastic block picking from the left drawer: a success mode and a no-change mode
    pick = action(domain, "pick_up_object_in_object_on_left").effect
    prob = next(e for e in pick.effects if e.__class__.__name__ == "Probabilistic")
    weights = sorted(b.weight for b in prob.branches)
    assert len(weights) == 2 and 0.2 < weights[0] < 0.8
    assert any(b.effect.effects == () for b in prob.branches)  # the failure mode: (and)
    # exactly the truly hidden predicates are observable
    assert {o.name for o in domain.observables} == {"obs-nothing", "obs_has_dark_liquid", "obs_in"}
    rules = {r.name: r for r in domain.observations}
    assert rules["init_init_has_dark_liquid_true"].last_action == "init"
    assert any(r.startswith("active_look_into_object_in_front_of") for r in rules)


def test_run_directory_holds_every_stage_report_and_prior(learned_29):
    run = learned_29.run_dir
    for k, name in enumerate(STAGES, start=1):
        doc = json.loads((run / "stages" / f"{k:02d}_{name}.json").read_text())
        assert doc["stage"] == name and doc["data"]
    report = json.loads((run / "report.json").read_text())
    assert report["stages_run"] == list(STAGES)
    assert report["stages_not_run"] == {}
    assert report["counts"]["episodes"] == 29
    assert set(report["timings_sec"]) >= set(STAGES)
    assert report["observables"] == ["has_dark_liquid", "in"]
    prior = json.loads((run / "initial_state_prior.json").read_text())
    assert prior["hidden_predicates"] == ["has_dark_liquid", "in"]
    assert len(prior["initial_states"]) == 29
    assert all(f.startswith(("in(", "has_dark_liquid(")) for s in prior["initial_states"] for f in s)
    assert 0.0 < prior["facts"]["has_dark_liquid(pink_cup)"] < 1.0
    # the problem generator reads it
    from popddl.problems import load_prior

    loaded = load_prior(run / "initial_state_prior.json")
    assert len(loaded.initial_states) == 29


def test_analyze_against_the_worlds_true_model(learned_29, tmp_path):
    from popddl.tabletop import reference_domain

    ref = reference_domain()
    ref_path = tmp_path / "reference.pddl"
    ref_path.write_text(ref if isinstance(ref, str) else text_of(ref))
    learned = parse_file(learned_29.domain_path).domains[0]
    result = compare(learned, parse_file(ref_path).domains[0])
    assert result["observables"]["missing"] == [] and result["observables"]["spurious"] == []
    p = result["preconditions"]
    assert p["found"] >= 5 * (p["missing"] + p["spurious"])
    assert result["max_observation_error"] is not None and result["max_observation_error"] < 0.2


def test_same_dataset_same_domain(tabletop_29, learned_29, tmp_path):
    again = learn(tabletop_29, tmp_path / "again")
    assert again.domain_text == learned_29.domain_text


# ---------------------------------------------------------------------------------------
# resume, extend


def test_resume_from_a_stage_reuses_the_saved_outputs(small_dataset, tmp_path):
    run = tmp_path / "run"
    first = learn(small_dataset, run)
    # an edited stage file is what the later stages see: drop every observable
    path = run / "stages" / "06_observability.json"
    doc = json.loads(path.read_text())
    doc["data"]["observables"] = []
    path.write_text(json.dumps(doc))
    resumed = learn(small_dataset, run, from_stage="observation")
    assert resumed.report["stages_reloaded"] == list(STAGES[:6])
    assert resumed.report["stages_run"] == ["observation"]
    assert "obs_in" in first.domain_text and "obs_in" not in resumed.domain_text


def test_resume_with_an_edited_goal_that_a_step_contradicts(small_dataset, tmp_path):
    run = tmp_path / "run"
    learn(small_dataset, run)
    path = run / "stages" / "02_grounding.json"
    doc = json.loads(path.read_text())
    doc["data"]["episodes"][2]["goal"].append({"fact": "open(yellow_drawer)", "value": False})
    path.write_text(json.dumps(doc))
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, run, from_stage="reconstruction")
    d = exc.value.diagnostics[0]
    assert d.code == "L301" and d.breadcrumb == ("episode episode2", "step 3")
    assert "open the yellow drawer" in d.found


def test_resume_needs_the_earlier_outputs(small_dataset, tmp_path):
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, tmp_path / "empty", from_stage="operators")
    assert exc.value.diagnostics[0].code == "L001"
    assert exc.value.diagnostics[0].file.endswith("01_concepts.json")


def test_corrupt_stage_file_is_a_located_error(small_dataset, tmp_path):
    run = tmp_path / "run"
    learn(small_dataset, run)
    (run / "stages" / "03_reconstruction.json").write_text('{"stage": "reconstruction", "data": ')
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, run, from_stage="operators")
    d = exc.value.diagnostics[0]
    assert d.code == "L001" and d.line == 1


def test_extend_updates_known_operators_and_learns_new_ones(small_dataset, tmp_path):
    base = tmp_path / "base"
    learn(small_dataset, base)
    before = {p.name: p.read_bytes() for p in base.rglob("*") if p.is_file()}
    more = tmp_path / "more"
    for i in range(2):  # two more episodes with a successful first pick, then close
        sc = cup_then_drawer(f"episode{i}")
        sc.step("close the yellow drawer on the left", {"open(yellow_drawer)": 0}, duration=18)
        sc.write(more)
    # the source run's operators picked the block 4 times in 7 attempts
    res = learn(more, tmp_path / "extended", LearnOptions(estimate="frequency"), extend=base)
    ops = {o["name"]: o for o in res.report["operators"]}
    assert ops["pick_up_object_in_object_on_left"]["instances"] == 9
    assert ops["pick_up_object_in_object_on_left"]["success_probability"] == pytest.approx(6 / 9, abs=1e-6)
    assert ops["close_object_on_left"]["instances"] == 2  # unseen before: learned from the new data
    assert ops["close_object_on_left"]["reward"] == pytest.approx(-18.0)
    assert "close_object_on_left" in res.domain_text
    assert sorted(res.report["renamed_episodes"]) == ["episode0 -> episode0_2", "episode1 -> episode1_2"]
    after = {p.name: p.read_bytes() for p in base.rglob("*") if p.is_file()}
    assert before == after  # the source run is never modified


@pytest.mark.parametrize("text_first", [True, False])
def test_extend_across_text_only_and_scene_data(small_dataset, tmp_path, text_first):
    scene = learn(small_dataset, tmp_path / "scene")
    text = learn(AUTHORS, tmp_path / "text")
    if text_first:
        mixed = learn(small_dataset, tmp_path / "mixed", extend=tmp_path / "text")
    else:
        mixed = learn(AUTHORS, tmp_path / "mixed", extend=tmp_path / "scene")
    # the text-only steps have no perceived states: they must not empty the preconditions or
    # add effect-less modes, but they do count for the rewards
    by_name = {o.name: o for o in mixed.artifacts["review"].operators}
    for op in scene.artifacts["review"].operators:
        got = by_name[op.name]
        assert got.precondition == op.precondition and got.constraints == op.constraints
        assert [(m.effect, m.count) for m in got.modes] == [(m.effect, m.count) for m in op.modes]
    pick = "pick_up_object_in_object_on_left"
    def instances(result):
        return next(o["instances"] for o in result.report["operators"] if o["name"] == pick)

    ops = {o["name"]: o for o in mixed.report["operators"]}
    assert ops[pick]["instances"] == instances(scene) + instances(text) == 7 + 11
    durations = [s.duration for e in mixed.artifacts["grounding"].episodes for s in e.steps
                 if s.operator == pick]
    assert ops[pick]["reward"] == pytest.approx(-sum(durations) / len(durations), abs=1e-6)
    assert "in" in mixed.report["observables"]


def test_resuming_a_text_only_run_from_a_scene_stage(tmp_path):
    run = tmp_path / "run"
    first = learn(AUTHORS, run)
    again = learn(AUTHORS, run, from_stage="review")
    assert again.report["stages_reloaded"] == ["concepts", "grounding", "operators"]
    assert set(again.report["stages_not_run"]) == {"reconstruction", "review", "observability",
                                                  "observation"}
    assert again.domain_text == first.domain_text


def test_extend_refuses_to_write_into_the_source_run(small_dataset, tmp_path):
    base = tmp_path / "base"
    learn(small_dataset, base)
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, base, extend=base)
    assert exc.value.diagnostics[0].code == "L003"


# ---------------------------------------------------------------------------------------
# the authors' text-only annotations


def test_text_only_annotations_give_a_skeleton_with_the_authors_rewards(tmp_path):
    # the paper's empirical frequencies reproduce the authors' numbers exactly
    res = learn(AUTHORS, tmp_path / "run", LearnOptions(estimate="frequency"))
    assert set(res.report["stages_not_run"]) == {"reconstruction", "review", "observability", "observation"}
    assert all("no scene data" in why for why in res.report["stages_not_run"].values())
    mine = parse_file(res.domain_path).domains[0]
    assert not [d for d in check(mine) if d.is_error]
    theirs = parse_file(AUTHORS_DOMAIN).domains[0]
    # same operator interfaces as the authors' learned domain
    assert {a.name: [p.type for p in a.parameters] for a in mine.actions} == {
        a.name: [p.type for p in a.parameters] for a in theirs.actions
    }
    result = compare(mine, theirs)
    for row in result["operators"]:
        assert row["reward"]["learned"] == pytest.approx(row["reward"]["reference"], abs=1e-6), row
    ops = {o["name"]: o for o in res.report["operators"]}
    assert ops["pick_up_object_in_object_on_left"]["success_probability"] == 0.636364
    assert ops["pick_up_object_in_object_on_left"]["instances"] == 11
    assert not (tmp_path / "run" / "initial_state_prior.json").exists()


# ---------------------------------------------------------------------------------------
# variants and encodings


def test_marker_encoding_is_equivalent_for_analysis(small_dataset, tmp_path):
    a = learn(small_dataset, tmp_path / "a")
    b = learn(small_dataset, tmp_path / "b", LearnOptions(observation_encoding="marker"))
    da = parse_file(a.domain_path).domains[0]
    db = parse_file(b.domain_path).domains[0]
    assert not [d for d in check(db) if d.is_error]
    assert any(c.type == "last_action_marker" for c in db.constants)
    assert all(r.last_action is None for r in db.observations)
    result = compare(db, da)
    assert result["preconditions"]["missing"] == result["preconditions"]["spurious"] == 0
    assert result["max_probability_error"] == 0.0
    assert result["max_observation_error"] == 0.0


@pytest.mark.parametrize("variant", ["full", "open-pass", "no-active-obs", "deterministic"])
def test_every_bench_variant_learns_a_checked_domain(small_dataset, tmp_path, variant):
    res = learn_dataset(small_dataset, tmp_path / variant, variant=variant)
    domain = parse_file(res.domain_path).domains[0]
    assert not [d for d in check(domain) if d.is_error]
    if variant == "deterministic":
        assert not domain.observations and "(probabilistic" not in res.domain_text


def test_unknown_variant(small_dataset, tmp_path):
    with pytest.raises(PopddlError):
        learn_dataset(small_dataset, tmp_path / "x", variant="magic")


# ---------------------------------------------------------------------------------------
# CLI


def test_cli_learn_and_analyze(small_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["learn", str(small_dataset), "--out", str(run)]) == 0
    out = capsys.readouterr().out
    assert "learned 4 operators" in out and "partially observable: in" in out
    assert (run / "domain.pddl").is_file() and (run / "report.json").is_file()
    assert main(["learn", str(small_dataset), "--out", str(run), "--from-stage", "review", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["stages_reloaded"] == ["concepts", "grounding", "reconstruction", "operators"]
    assert main(["analyze", str(run / "domain.pddl"), "--reference", str(run / "domain.pddl"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["preconditions"]["missing"] == 0 and result["preconditions"]["spurious"] == 0
    assert main(["analyze", str(run / "domain.pddl"), "--reference", str(AUTHORS_DOMAIN)]) == 0
    assert "operators" in capsys.readouterr().out


def test_cli_bad_dataset_is_a_located_error_not_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad"
    (bad / "episode0").mkdir(parents=True)
    (bad / "episode0" / "annotations.json").write_text("{not json")
    assert main(["learn", str(bad), "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "annotations.json:1" in err and "Traceback" not in err
    assert not (tmp_path / "run" / "domain.pddl").exists()


def test_cli_episode_without_steps(tmp_path, capsys):
    root = tmp_path / "demos"
    cup_then_drawer("episode0").write(root)
    empty = cup_then_drawer("episode1")
    empty.records = empty.records[:1]
    empty.t = 0.0
    empty.write(root)
    assert main(["learn", str(root), "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "L101" in err and "episode episode1" in err


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_exactly_the_hidden_predicates_are_observable_across_seeds(tmp_path, seed):
    demos = tmp_path / "demos"
    assert main(["demos", "generate", "--out", str(demos), "--seed", str(seed)]) == 0
    res = learn(demos, tmp_path / "run")
    assert res.report["observables"] == ["has_dark_liquid", "in"]
    assert res.report["unresolved"] == []


def test_synthetic_fixture_is_seeded(tmp_path):
    from popddl.learn.synthetic import generate

    a = generate(tmp_path / "a", episodes=5, seed=3)
    b = generate(tmp_path / "b", episodes=5, seed=3)
    for k in range(5):
        name = f"episode{k}/annotations.json"
        assert (a / name).read_text() == (b / name).read_text()
    res = learn(a, tmp_path / "run")
    assert res.report["counts"]["episodes"] == 5


def test_a_new_run_removes_stale_stage_outputs(small_dataset, tmp_path):
    run = tmp_path / "run"
    learn(small_dataset, run)
    assert (run / "stages" / "07_observation.json").exists()
    res = learn(AUTHORS, run)  # text-only: the scene stages do not run
    assert not (run / "stages" / "07_observation.json").exists()
    assert not (run / "stages" / "03_reconstruction.json").exists()
    assert not (run / "initial_state_prior.json").exists()
    assert res.report["stages_run"] == ["concepts", "grounding", "operators"]
    # resuming the text-only run never picks up the older run's scene stages
    again = learn(AUTHORS, run, from_stage="observation")
    assert again.report["stages_reloaded"] == ["concepts", "grounding", "operators"]
    assert again.domain_text == res.domain_text and "observation" in again.report["stages_not_run"]


def test_a_backend_object_can_replace_stages(small_dataset, tmp_path):
    from popddl.learn.offline import OfflineBackend

    class Edited(OfflineBackend):
        """Like an LLM backend that formulates its own goals: here, none at all."""

        name = "edited"

        def grounding(self, episodes, concepts, options):
            g = super().grounding(episodes, concepts, options)
            return g.model_copy(update={"episodes": [e.model_copy(update={"goal": []}) for e in g.episodes]})

    res = learn(small_dataset, tmp_path / "run", backend=Edited())
    assert res.report["backend"] == "edited"
    saved = json.loads((tmp_path / "run" / "stages" / "02_grounding.json").read_text())
    assert all(e["goal"] == [] for e in saved["data"]["episodes"])
    with pytest.raises(PopddlError):
        learn(small_dataset, tmp_path / "bad", backend=object())


def test_cli_unwritable_run_directory_is_located(small_dataset, tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["learn", str(small_dataset), "--out", str(blocker / "run")]) == 1
    err = capsys.readouterr().err
    assert "L004" in err and str(blocker) in err and "cannot write the run directory" in err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("value", ["2", "-0.1", "nan"])
def test_cli_threshold_out_of_range_is_a_usage_error(small_dataset, tmp_path, capsys, value):
    assert main(["learn", str(small_dataset), "--out", str(tmp_path / "run"), "--threshold", value]) == 2
    assert "--threshold" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_options_out_of_range_are_refused_by_the_library():
    for bad in ({"observability_threshold": float("nan")}, {"known_fraction": 1.5},
                {"min_contradictions": -1}, {"observation_encoding": "markers"}):
        with pytest.raises(PopddlError) as exc:
            LearnOptions(**bad)
        assert exc.value.diagnostics[0].code == "L002"
    assert LearnOptions(observability_threshold=0, known_fraction=1).known_fraction == 1


@pytest.mark.parametrize("flags", [["--open-pass", "--deterministic"],
                                   ["--no-active-obs", "--open-pass"],
                                   ["--from-stage", "review", "--extend", "{source}"]])
def test_cli_conflicting_options_are_usage_errors(small_dataset, tmp_path, capsys, flags):
    flags = [f.format(source=small_dataset) for f in flags]  # --extend needs a real folder
    assert main(["learn", str(small_dataset), "--out", str(tmp_path / "run"), *flags]) == 2
    assert "give at most one" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_extend_needs_a_learned_run(small_dataset, tmp_path):
    not_a_run = tmp_path / "plain"
    not_a_run.mkdir()
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, tmp_path / "new", extend=not_a_run)
    d = exc.value.diagnostics[0]
    assert d.code == "L003" and "not a learned run directory" in d.message
    base = tmp_path / "base"
    learn(small_dataset, base)
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, tmp_path / "new", extend=base, from_stage="review")
    assert exc.value.diagnostics[0].code == "L003"


def test_non_utf8_stage_file_is_a_located_error(small_dataset, tmp_path):
    run = tmp_path / "run"
    learn(small_dataset, run)
    (run / "stages" / "01_concepts.json").write_bytes(b'{"stage": "concepts\xff"}')
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, run, from_stage="grounding")
    d = exc.value.diagnostics[0]
    assert d.code == "L001" and d.file.endswith("01_concepts.json")


def test_cli_analyze_refuses_a_domain_that_fails_check(small_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["learn", str(small_dataset), "--out", str(run)]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad.pddl"
    bad.write_text("(define (domain x)\n  (:predicates (p ?x - foo)))\n")
    assert main(["analyze", str(run / "domain.pddl"), "--reference", str(bad)]) == 1
    captured = capsys.readouterr()
    assert f"{bad}:2:" in captured.err and "C001" in captured.err and captured.out == ""
    # a path that does not exist is a usage error, as for popddl check
    assert main(["analyze", str(tmp_path / "missing.pddl"), "--reference", str(bad)]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_paths_that_do_not_exist_or_are_the_wrong_kind_are_usage_errors(small_dataset, tmp_path,
                                                                           capsys):
    missing, a_file = tmp_path / "missing", tmp_path / "f.txt"
    a_file.write_text("x")
    for args in (["learn", str(missing), "--out", str(tmp_path / "r")],
                 ["learn", str(a_file), "--out", str(tmp_path / "r")],
                 ["learn", str(small_dataset), "--out", str(tmp_path / "r"), "--extend", str(missing)],
                 ["demos", "validate", str(missing)], ["demos", "replay", str(a_file)],
                 ["analyze", str(tmp_path), "--reference", str(a_file)]):
        assert main(args) == 2, args
        assert "Invalid value" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("inside", [".", "run", "episode0/run"])
def test_run_directory_inside_the_dataset_is_refused(small_dataset, capsys, inside):
    before = sorted(p.relative_to(small_dataset) for p in small_dataset.rglob("*"))
    assert main(["learn", str(small_dataset), "--out", str(small_dataset / inside)]) == 1
    err = capsys.readouterr().err
    assert "L004" in err and "must be outside the dataset folder" in err
    assert sorted(p.relative_to(small_dataset) for p in small_dataset.rglob("*")) == before


def test_deeply_nested_stage_file_is_a_located_error(small_dataset, tmp_path):
    run = tmp_path / "run"
    learn(small_dataset, run)
    (run / "stages" / "01_concepts.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, run, from_stage="grounding")
    d = exc.value.diagnostics[0]
    assert d.code == "L001" and d.file.endswith("01_concepts.json") and "too deeply" in d.message


def test_a_foreign_non_empty_folder_is_not_overwritten(small_dataset, tmp_path):
    mine = tmp_path / "project"
    mine.mkdir()
    (mine / "domain.pddl").write_text("my own domain")
    with pytest.raises(PopddlError) as exc:
        learn(small_dataset, mine)
    d = exc.value.diagnostics[0]
    assert d.code == "L004" and "domain.pddl" in d.found
    assert (mine / "domain.pddl").read_text() == "my own domain"
    assert sorted(p.name for p in mine.iterdir()) == ["domain.pddl"]
    # an empty folder, or an earlier run, is fine
    (tmp_path / "empty").mkdir()
    learn(small_dataset, tmp_path / "empty")
    learn(small_dataset, tmp_path / "empty")
