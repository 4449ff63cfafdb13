"""Views of each grounding stage, for ``popddl ground --dump`` (JSON-ready dicts)."""

from __future__ import annotations

from popddl.ground.normalize import dump_normalized
from popddl.ground.task import GroundTask, atom_text

STAGES = ("normalize", "reachable", "actions", "observations", "mutex", "belief", "compiled", "timings")


def _dnf(task: GroundTask, d) -> str:
    if d is None:
        return "(none)"
    if not d:
        return "false"
    out = []
    for pos, neg in d:
        lits = [atom_text(task.atoms[i]) for i in pos] + [f"(not {atom_text(task.atoms[i])})" for i in neg]
        out.append("(and " + " ".join(lits) + ")" if lits else "true")
    return " | ".join(out)


def _names(task: GroundTask, ids) -> list[str]:
    return [atom_text(task.atoms[i]) for i in ids]


def dump_stage(task: GroundTask, stage: str, model=None) -> object:
    if stage == "normalize":
        return dump_normalized(task.norm)
    if stage == "reachable":
        return {
            "fluent": [atom_text(a) for a in task.atoms],
            "static": [atom_text(a) for a in task.static_atoms],
        }
    if stage == "actions":
        out = []
        for a in task.actions:
            out.append({
                "action": a.name,
                "precondition": _dnf(task, a.pre),
                "outcomes": [
                    {
                        "prob": o.prob,
                        "label": list(o.label),
                        "add": _names(task, o.adds),
                        "del": _names(task, o.dels),
                        "reward": o.reward,
                        "when": [
                            {"if": _dnf(task, p.cond), "add": _names(task, p.adds),
                             "del": _names(task, p.dels), "reward": p.reward}
                            for p in o.conditional
                        ],
                    }
                    for o in a.outcomes
                ],
            })
        return out
    if stage == "observations":
        obs = [atom_text(o) for o in task.observables]
        return {
            "observables": obs,
            "rules": [
                {
                    "rule": r.name,
                    "last_action": r.last_action,
                    "condition": _dnf(task, r.cond),
                    "branches": [
                        {"prob": b.prob, "true": [obs[i] for i in b.true], "false": [obs[i] for i in b.false]}
                        for b in r.branches
                    ],
                }
                for r in task.rules
            ],
        }
    if stage == "mutex":
        return [
            {"source": g.source, "invariant": g.invariant, "atoms": _names(task, g.atoms)}
            for g in task.mutex_groups
        ]
    if stage == "belief":
        def view(fb):
            return {
                "certain": _names(task, fb.certain),
                "factors": [
                    {"kind": f.kind, "scope": _names(task, f.scope),
                     "rows": [{"prob": p, "true": _names(task, ids)} for p, ids in f.rows]}
                    for f in fb.factors
                ],
            }
        return {"belief": view(task.belief), "init": view(task.init) if task.init is not None else None}
    if stage == "compiled":
        m = model
        out = {
            "state_words": m.state_words,
            "num_atoms": len(m.atom_names),
            "num_actions": m.num_actions,
            "num_observables": m.num_observables,
            "observation_ids": "packed" if m.num_observables <= 31 else "content-hash",
            "inapplicable_reward": m.inapplicable_reward,
            "goal_reward": m.goal_reward,
            "actions": [],
        }
        for a in range(m.num_actions):
            pos, neg = m.precondition_rows(a)
            add, dele = m.outcome_rows(a)
            o0 = int(m.out_start[a])
            out["actions"].append({
                "id": a,
                "action": m.action_names[a],
                "pre": [{"pos": _hex(p), "neg": _hex(n)} for p, n in zip(pos, neg, strict=True)],
                "outcomes": [
                    {"prob": float(m.out_prob[o0 + j]), "add": _hex(add[j]), "del": _hex(dele[j]),
                     "reward": float(m.out_reward[o0 + j])}
                    for j in range(len(add))
                ],
                "conditional_parts": int(m.part_start[a + 1] - m.part_start[a]),
            })
        return out
    if stage == "timings":
        return {k: round(v, 6) for k, v in task.timings.items()}
    raise ValueError(f"unknown stage {stage!r}; choose from {', '.join(STAGES)}")


def _hex(words) -> str:
    # most significant word first, like a number
    return "0x" + "_".join(f"{int(w):016x}" for w in reversed(words))


def format_text(stage: str, data) -> str:
    """A plain-text rendering of ``dump_stage`` output."""
    lines: list[str] = []

    def walk(x, indent=0):
        pad = "  " * indent
        if isinstance(x, dict):
            for k, v in x.items():
                if isinstance(v, dict | list) and v:
                    lines.append(f"{pad}{k}:")
                    walk(v, indent + 1)
                else:
                    lines.append(f"{pad}{k}: {v if v != [] else '[]'}")
        elif isinstance(x, list):
            for v in x:
                if isinstance(v, dict | list):
                    lines.append(f"{pad}-")
                    walk(v, indent + 1)
                else:
                    lines.append(f"{pad}- {v}")
        else:
            lines.append(f"{pad}{x}")

    walk(data)
    return "\n".join(lines)
