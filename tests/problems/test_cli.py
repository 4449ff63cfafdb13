import json

from popddl.cli import main
from popddl.lang import parse_file
from popddl.lang.writer import write

GOAL = "(and (in blue_block yellow_drawer) (not (open yellow_drawer)))"


def _inputs(tmp_path, drawer_domain, drawer_scene_dict):
    dom = tmp_path / "domain.pddl"
    dom.write_text(write(drawer_domain))
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(drawer_scene_dict))
    prior = tmp_path / "prior.json"
    prior.write_text(
        json.dumps(
            {
                "initial_states": [
                    {"in(blue_block,green_drawer)": 1, "in(blue_block,yellow_drawer)": 0}
                ]
            }
        )
    )
    return dom, scene, prior


def test_problem_generate_writes_a_readable_file(
    tmp_path, drawer_domain, drawer_scene_dict, capsys
):
    dom, scene, prior = _inputs(tmp_path, drawer_domain, drawer_scene_dict)
    out = tmp_path / "problem.pddl"
    code = main(
        [
            "problem",
            "generate",
            "--domain",
            str(dom),
            "--scene",
            str(scene),
            "--goal",
            GOAL,
            "--prior",
            str(prior),
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    assert "5 hidden facts in 3 factors" in capsys.readouterr().out
    pf = parse_file(out)
    assert pf.domains[0].name == "drawers-task"
    joints = [
        e.probability for e in pf.problems[0].init_belief if type(e).__name__ == "BeliefJoint"
    ]
    assert joints[:2] == [0.75, 0.25]  # 0.5 * (1, 0) + 0.5 * uniform


def test_problem_generate_bad_goal_leaves_no_file(
    tmp_path, drawer_domain, drawer_scene_dict, capsys
):
    dom, scene, _prior = _inputs(tmp_path, drawer_domain, drawer_scene_dict)
    out = tmp_path / "problem.pddl"
    code = main(
        [
            "problem",
            "generate",
            "--domain",
            str(dom),
            "--scene",
            str(scene),
            "--goal",
            "(in blue_block)",
            "--out",
            str(out),
        ]
    )
    assert code == 1
    assert "'in' takes 2 argument(s)" in capsys.readouterr().err
    assert not out.exists()


def test_problem_generate_bad_scene_json(tmp_path, drawer_domain, drawer_scene_dict, capsys):
    dom, scene, _ = _inputs(tmp_path, drawer_domain, drawer_scene_dict)
    scene.write_text('{"objects": {"a": "block"},\n "visual_state": {')
    code = main(
        [
            "problem",
            "generate",
            "--domain",
            str(dom),
            "--scene",
            str(scene),
            "--goal",
            GOAL,
            "--out",
            str(tmp_path / "p.pddl"),
        ]
    )
    assert code == 1
    assert f"{scene}:2:" in capsys.readouterr().err
