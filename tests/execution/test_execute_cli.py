import json

from popddl.cli import main


def test_execute_on_a_generated_tabletop_problem(tmp_path, capsys):
    from popddl.tabletop.domain import reference_domain

    domain = tmp_path / "domain.pddl"
    domain.write_text(reference_domain())
    problem = tmp_path / "problem.pddl"
    assert (
        main(
            [
                "problem",
                "generate",
                "--domain",
                str(domain),
                "--task",
                "push_box",
                "--seed",
                "0",
                "--out",
                str(problem),
            ]
        )
        == 0
    )
    script = tmp_path / "feedback.json"
    script.write_text(
        json.dumps(
            [
                {
                    "success": True,
                    "observations": ["obs_in(purple_block,green_drawer)"],
                },  # unknown object
                ["not", "an", "entry"],  # malformed
                {"success": True, "observations": []},
                {"success": True, "observations": []},
            ]
        )
    )
    log_dir = tmp_path / "log"
    code = main(
        [
            "execute",
            str(problem),
            "--feedback-script",
            str(script),
            "--log",
            str(log_dir),
            "-K",
            "50",
            "--time-per-move",
            "0.05",
            "--particles",
            "200",
        ]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    text = out.out
    assert "unknown observable literal 'obs_in(purple_block,green_drawer)'" in text
    assert "feedback entry is malformed" in text
    records = [json.loads(line) for line in (log_dir / "steps.jsonl").read_text().splitlines()]
    assert (
        records[0]["action"]
        == "(push_object_on_object_on_right_to_object_on_left black_box green_drawer yellow_drawer)"
    )
    assert records[0]["feedback"]["source"].endswith("entry 3")
    assert records[-1]["action"] == "(report_completion)"
    assert "completion_reported" in records[-1]["belief"]
    assert all(r["planning_time"] >= 0 for r in records)


def test_execute_missing_script_is_a_clear_error(tmp_path, capsys):
    assert (
        main(
            ["execute", str(tmp_path / "d.pddl"), "--feedback-script", str(tmp_path / "nope.json")]
        )
        == 1
    )
    assert "feedback script not found" in capsys.readouterr().err
