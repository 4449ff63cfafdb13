"""Recorded answers of a model that judges every LLM stage correctly, for tests and costs.

A demonstration dataset with structured perceived states has a known right answer for every
question the LLM backend asks: the offline backend's artifacts on that dataset. This module
turns them into :class:`popddl.llm.testing.ReplayServer` rules, one per question, and makes
a copy of the dataset whose steps carry scene descriptions instead of perceived states (the
paper's input). The LLM backend with every stage on the model then learns, from the copy,
the domain the offline backend learns from the original; the tests check exactly that, and
``python -m popddl.llm.recorded`` measures what such a run costs per stage.

The token counts are the replay server's estimate (about four characters per token of the
request's JSON and of the answer), not a real tokenizer's.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from popddl.llm.testing import ReplayServer, Reply


def describe_state(visual: dict) -> str:
    """A plain scene description of a perceived state, as a scene describer would write it
    (unknown facts are not mentioned)."""
    seen = [f"{fact} is {'so' if value else 'not so'}" for fact, value in visual.items()
            if value is not None]
    return "; ".join(seen) + "."


def text_only_copy(source: str | Path, target: str | Path) -> dict[tuple[str, int], dict]:
    """Copy the dataset, replacing every step's ``visual_state`` with a scene description.
    Returns the removed states by (episode, step index)."""
    target = Path(target)
    shutil.copytree(source, target)
    removed = {}
    for path in sorted(target.glob("*/annotations.json")):
        doc = json.loads(path.read_text(encoding="utf-8"))
        for step in doc["steps"]:
            visual = step.pop("visual_state", None)
            if visual is not None:
                removed[(doc["episode_name"], step["step_index"])] = visual
                step["scene_description"] = describe_state(visual)
        path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return removed


def _reading(value) -> str:
    return {1: "positive", 0: "negative"}.get(value, "unclear")


def record_correct_answers(server: ReplayServer, dataset: str | Path, options=None,
                           run_dir: str | Path | None = None, visual_batch: int = 1):
    """Rules on ``server`` answering every LLM stage as the offline backend's artifacts on
    ``dataset`` say (visual states also ``visual_batch`` scenes per question). Returns the
    offline :class:`popddl.learn.pipeline.LearnResult`."""
    from popddl.learn import pipeline
    from popddl.learn.data import fact_key
    from popddl.learn.lifting import ground_literal
    from popddl.learn.options import LearnOptions

    options = options or LearnOptions()
    own = run_dir is None
    run_dir = Path(tempfile.mkdtemp(prefix="popddl-recorded-")) if own else Path(run_dir)
    try:
        result = pipeline.learn(dataset, run_dir, options)
    finally:
        if own:
            shutil.rmtree(run_dir, ignore_errors=True)
    art = result.artifacts
    concepts = art["concepts"]
    server.on("Below are robot demonstrations", Reply.json(
        concepts.model_dump(include={"types", "categories", "predicates", "operators"})))
    server.on("These predicates were perceived differently", Reply.json({"observables": [
        {"predicate": p, "name": f"obs_{p}", "meaning": f"the camera reports {p} as holding"}
        for p in art["observability"].observables]}))
    # the review finds every representative step as the model describes it
    server.on("is used in step ", Reply.json({"consistent": True, "mismatches": []}))
    recon = {t.name: t for t in art["reconstruction"].episodes}
    reviewed = {t.name: t for t in art["review"].trajectories}
    intents = art["observability"].intents
    hidden = set(art["observability"].observables)
    for ep in art["grounding"].episodes:
        visuals = [ep.initial_visual, *(s.visual for s in ep.steps)]
        indices = [0, *(s.index for s in ep.steps)]
        for index, visual in zip(indices, visuals, strict=True):
            if visual is not None:
                server.on(f"Scene (episode {ep.name}, after step {index}):",
                          Reply.json({"facts": visual}))
        if visual_batch > 1:  # the backend asks for consecutive scenes, in order
            known = [(i, v) for i, v in zip(indices, visuals, strict=True) if v is not None]
            for start in range(0, len(known), visual_batch):
                chunk = known[start:start + visual_batch]
                server.on(f"Scenes of episode {ep.name}:\n\nStep {chunk[0][0]} (", Reply.json(
                    {"steps": [{"step": i, "facts": v} for i, v in chunk]}))
        server.on(f"Steps of episode {ep.name}:", Reply.json(
            {"steps": [{"index": s.index, "operator": s.operator, "args": s.args}
                       for s in ep.steps]}))
        server.on(f"(episode {ep.name})", Reply.json(
            {"goal": [{"fact": g.fact, "value": g.value} for g in ep.goal]}))
        traj = recon.get(ep.name)
        if traj is None:
            continue
        for s, eff in zip(ep.steps, traj.effects, strict=True):
            server.on(f"The robot carried out step {s.index} of episode {ep.name}:", Reply.json(
                {"add": [g.fact for g in eff if g.value],
                 "delete": [g.fact for g in eff if not g.value]}))
        initial = set(traj.initial)
        kept = {g.fact for g in traj.goal}
        server.on(f"Episode {ep.name}, instruction", Reply.json({
            "facts": {f: int(f in initial) for f in traj.facts},
            "sources": dict(traj.initial_source),
            "drop_goal": [g.fact for g in ep.goal if g.fact not in kept]}))
        final = reviewed.get(ep.name)
        for t, (index, visual) in enumerate(zip(indices, visuals, strict=True)):
            state = set(final.states[t]) if final else set()
            for fact, value in (visual or {}).items():
                if value is not None and bool(value) != (fact in state):
                    action = ep.steps[t - 1].text if t else "the initial scene"
                    server.on(f"In episode {ep.name} after step {index} (\"{action}\"):\nthe "
                              f"reconstructed state says {fact} is ", Reply.json(
                                  {"verdict": "partially_observable",
                                   "reason": "the view does not show it reliably"}))
        for s in ep.steps:
            if s.kind != "perception":
                continue
            intent = intents.get(s.operator)
            fact = None
            if intent and all(not a.startswith("?obs") for a in intent[1:]):
                fact = fact_key(ground_literal(
                    _Lifted(intent[0], list(intent[1:])), s.args))
            if fact is None:  # no offline intent: the first hidden fact about an argument
                fact = next((f for f in (s.visual or {}) if f.split("(", 1)[0] in hidden
                             and any(a in f for a in s.args)), None)
            if fact is not None:
                server.on(f"in episode {ep.name}, step {s.index}.", Reply.json(
                    {"fact": fact, "outcome": _reading((s.visual or {}).get(fact))}))
    return result


class _Lifted:
    """The two fields of a lifted literal that grounding it reads."""

    def __init__(self, predicate: str, args: list[str]):
        self.predicate = predicate
        self.args = args


def measure(episodes: int = 29, seed: int = 0, visual_batch: int = 1) -> dict:
    """One LLM-backed run with every stage on the model, answered over HTTP from recorded
    answers, then a replay-only rerun. Returns the accounting and the run's figures."""
    from popddl.learn import pipeline
    from popddl.learn.options import LearnOptions
    from popddl.learn.synthetic import generate
    from popddl.llm.client import LLMClient
    from popddl.llm.config import LLMConfig
    from popddl.llm.stages import ALL_STAGES, LLMBackend

    with tempfile.TemporaryDirectory(prefix="popddl-llm-cost-") as tmp, ReplayServer() as server:
        root = Path(tmp)
        generate(root / "data", episodes=episodes, seed=seed)
        text_only_copy(root / "data", root / "text")
        options = LearnOptions(domain_name="tabletop")
        offline = record_correct_answers(server, root / "data", options, root / "offline",
                                         visual_batch)
        figures = {}
        for label, replay in (("first", False), ("replay", True)):
            config = LLMConfig(base_url=server.base_url, api_key="sk-local", timeout_sec=30,
                               cache_dir=root / "cache", replay_only=replay)
            backend = LLMBackend(LLMClient(config), stages=ALL_STAGES, visual_batch=visual_batch)
            before = server.request_count
            t0 = time.perf_counter()
            run = pipeline.learn(root / "text", root / label, options, backend=backend)
            figures[label] = {
                "seconds": round(time.perf_counter() - t0, 2),
                "requests": server.request_count - before,
                "same_domain_as_offline": run.domain_text == offline.domain_text,
                "counts": run.report["counts"],
                "usage": backend.usage(),
            }
        figures["steps"] = sum(len(e.steps) + 1 for e in offline.artifacts["grounding"].episodes)
        return figures


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m popddl.llm.recorded",
                                     description="cost of an LLM-backed learning run, per stage, "
                                     "measured on recorded answers")
    parser.add_argument("--episodes", type=int, default=29)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--visual-batch", type=int, default=1)
    args = parser.parse_args(argv)
    figures = measure(args.episodes, args.seed, args.visual_batch)
    first = figures["first"]
    print(f"{args.episodes} episodes, {figures['steps']} steps (step 0 included); "
          f"first run {first['requests']} requests in {first['seconds']} s, replay-only rerun "
          f"{figures['replay']['requests']} requests in {figures['replay']['seconds']} s; "
          f"domain equals the offline backend's: {first['same_domain_as_offline']}")
    print("| stage | calls | repairs | input tokens | output tokens | cost-equivalent tokens |")
    print("|---|---|---|---|---|---|")
    stages = first["usage"]["stages"]
    for name, u in [*stages.items(), ("total", first["usage"]["total"])]:
        print(f"| {name} | {u['calls']} | {u['repairs']} | {u['input_tokens']:,} | "
              f"{u['output_tokens']:,} | {round(u['cost_equivalent_tokens']):,} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
