import json

import pytest
import toy_trials

from popddl.bench import episode
from popddl.bench.runner import BenchConfig, plan_jobs, run_jobs
from popddl.cli import main


@pytest.fixture
def toy_bench(monkeypatch):
    monkeypatch.setattr(episode, "prepare", toy_trials.no_prepare)
    monkeypatch.setattr(episode, "run_trial", toy_trials.tiger_trial)
    toy_trials.INTERRUPT_AT.clear()
    yield
    toy_trials.INTERRUPT_AT.clear()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--tasks", "push_box,fly_to_moon"], "unknown task id: fly_to_moon"),
        (["--methods", "po-pddl,magic"], "unknown method id: magic"),
    ],
)
def test_unknown_ids_list_what_is_valid(args, message, capsys, tmp_path):
    assert main(["bench", *args, "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert message in err
    if "task" in message:
        assert "push_box, block_in_drawer, cup_with_water, cups_then_blocks, box_cups_blocks" in err
    if "method" in message:
        assert "po-pddl, oracle, det-pddl, open-pass, no-active-obs" in err
    assert not (tmp_path / "o").exists()


def test_zero_trials_is_a_usage_error(capsys, tmp_path):
    assert main(["bench", "--trials", "0", "--out", str(tmp_path / "o")]) == 2
    assert "'--trials': 0 is not in the range 1<=x<=1000000" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_llm_method_without_endpoint(capsys, tmp_path, monkeypatch):
    for var in ("POPDDL_LLM_BASE_URL", "OPENAI_BASE_URL"):
        monkeypatch.delenv(var, raising=False)
    assert main(["bench", "--methods", "vlm-planner", "--out", str(tmp_path)]) == 1
    assert "needs an LLM endpoint and none is configured" in capsys.readouterr().err


def test_unusable_output_folder(capsys, tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("x")
    assert main(["bench", "--out", str(target)]) == 1
    assert "output folder is not a directory" in capsys.readouterr().err


def test_bench_json_and_files(toy_bench, capsys, tmp_path):
    out = tmp_path / "res"
    code = main(
        [
            "bench",
            "--tasks",
            "push_box",
            "--methods",
            "po-pddl,oracle",
            "--trials",
            "3",
            "--seed",
            "4",
            "--out",
            str(out),
            "--json",
            "--workers",
            "1",
        ]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    rows = data["results"]
    assert [(r["method"], r["task"]) for r in rows] == [
        ("po-pddl", "push_box"),
        ("oracle", "push_box"),
    ]
    assert set(rows[0]) == {
        "method",
        "task",
        "trials",
        "success_rate",
        "task_progress",
        "cumulative_reward",
        "se_cumulative_reward",
        "planning_time_per_step",
        "observation_calls",
    }
    assert rows[0]["trials"] == 3
    # common random numbers: both methods met the same three worlds
    saved = json.loads((out / "results.json").read_text())
    seeds = {
        m: [e["seed"] for e in saved["episodes"] if e["method"] == m] for m in ("po-pddl", "oracle")
    }
    assert seeds["po-pddl"] == seeds["oracle"]
    assert (
        (out / "results.csv")
        .read_text()
        .splitlines()[0]
        .startswith("method,task,trials,success_rate")
    )
    assert (out / "figure.png").read_bytes()[:4] == b"\x89PNG"
    assert all(e["explanation"] for e in saved["episodes"])


def test_interrupted_bench_writes_no_results(toy_bench, tmp_path):
    toy_trials.INTERRUPT_AT.append(1)
    out = tmp_path / "res"
    assert (
        main(
            [
                "bench",
                "--tasks",
                "push_box",
                "--methods",
                "po-pddl",
                "--trials",
                "3",
                "--out",
                str(out),
                "--workers",
                "1",
            ]
        )
        == 130
    )
    assert not (out / "results.json").exists() and not (out / "results.csv").exists()
    assert not list(out.glob(".*tmp"))


def test_results_do_not_depend_on_the_number_of_workers():
    config = BenchConfig(
        tasks=["push_box", "block_in_drawer"], methods=["po-pddl"], trials=3, seed=9
    )
    _, _, jobs = plan_jobs(config)
    one = run_jobs(jobs, toy_trials.tiger_trial, {}, workers=1)
    two = run_jobs(jobs, toy_trials.tiger_trial, {}, workers=2)
    strip = [(r.task, r.trial, r.seed, r.actions, r.cumulative_reward) for r in one]
    assert strip == [(r.task, r.trial, r.seed, r.actions, r.cumulative_reward) for r in two]


def test_bench_task_table_agrees_with_the_world():
    from popddl.bench.tasks import TASKS
    from popddl.tabletop.tasks import get_task

    for tid, t in TASKS.items():
        world_task = get_task(tid)
        assert (t.number, t.max_steps) == (world_task.number, world_task.step_limit)


def test_adaptation_alone_runs_no_trials(toy_bench, tmp_path, monkeypatch, capsys):
    from popddl.bench import adaptation

    calls = []

    def fake_adaptation(artifacts, out, **kw):
        calls.append(kw)
        run = {"trial": 0, "right_grasp_failures": 2, "first_left_grasp_step": None,
               "success": True}
        (out / "adaptation.json").write_text("{}")
        return {"runs": [run]}

    def no_trials(job, artifacts):
        raise AssertionError("--adaptation alone must not run the table's trials")

    monkeypatch.setattr(adaptation, "run_adaptation", fake_adaptation)
    monkeypatch.setattr(episode, "run_trial", no_trials)
    out = tmp_path / "res"
    assert main(["bench", "--adaptation", "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert calls and calls[0]["task_id"] == "block_in_drawer"
    assert not (out / "results.json").exists() and not (out / "figure.png").exists()
    assert "never grasped in the left drawer" in err and "step None" not in err


def test_adaptation_both_runs_the_table_too(toy_bench, tmp_path, monkeypatch):
    from popddl.bench import adaptation

    monkeypatch.setattr(adaptation, "run_adaptation", lambda a, out, **kw: {"runs": []})
    out = tmp_path / "res"
    assert main(["bench", "--adaptation", "both", "--tasks", "push_box", "--methods", "po-pddl",
                 "--trials", "2", "--no-figure", "--out", str(out), "--workers", "1"]) == 0
    assert (out / "results.json").exists()


def test_results_json_has_provenance_and_the_full_configuration(toy_bench, tmp_path):
    out = tmp_path / "res"
    assert main(["bench", "--tasks", "push_box", "--methods", "po-pddl", "--trials", "2",
                 "--no-figure", "--out", str(out), "--workers", "1", "--profile", "paper",
                 "--budget", "trials:auto"]) == 0
    data = json.loads((out / "results.json").read_text())
    prov = data["provenance"]
    assert prov["versions"]["python"] and prov["versions"]["numpy"]
    assert "commit" in prov["git"] and len(prov["load_average_start"]) == 3
    assert prov["machine"]["cpu_count"] >= 1 and prov["execution"]["workers"] == 1
    cfg = data["config"]
    assert cfg["gamma"] == 0.95 and cfg["profile"] == "paper" and cfg["K"] == 500
    assert cfg["search"]["budget"] == "trials:auto"
    assert cfg["search"]["per_method_task"]["po-pddl"]["push_box"] >= 1
    assert "out" not in cfg and "workers" not in cfg
