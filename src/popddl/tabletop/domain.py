"""The world's true model written as PO-PDDL text: the "oracle" domain and its problems.

Generated from the same tables the simulator runs on (:data:`skills.SKILLS` for operators,
:class:`skills.WorldConfig` for success probabilities and mean durations,
:class:`perception.PerceptionConfig` for observation probabilities), so the oracle and the
world cannot drift apart. Operator names follow the lifting rule; the predicates are the
perception vocabulary; the observables are ``obs_in`` and ``obs_has_dark_liquid``.

Modelling choices, where the world and PO-PDDL differ (also in ``docs/tabletop.md``):

* A knocked-over cup is modelled as losing its liquid with the -300 penalty; the
  vocabulary has no "knocked over" predicate (the episode ends there anyway).
* The passive cup-content judgement: by default the VLM makes it on the initial scene only
  (one ``:last-action init`` rule); with ``liquid_judgement="independent"`` after every
  action (one rule pair per action); with ``"persistent"`` it repeats its first judgement,
  which PO-PDDL cannot say without a memory predicate, so only the init rule is written
  (an approximation: the repeats carry no new information).
* A closed drawer's content is reported absent or unknown whatever it is: the rule says
  exactly that (it carries no information about which drawer, but the model must generate
  what the VLM reports, or a belief update would see an impossible observation).
* A failed drawer look falls back on the passive view, so the look rule mixes the two.
"""

from __future__ import annotations

from popddl.tabletop.perception import PerceptionConfig
from popddl.tabletop.skills import SKILLS, SkillParameters, WorldConfig
from popddl.tabletop.state import DRAWERS, SIDE, WorldState, category

DOMAIN_NAME = "tabletop_reference"

# Operator -> parameter types (only the trained instructions; the typing restricts them).
OPERATOR_TYPES: dict[str, tuple[str, ...]] = {
    "open_object_on_left": ("drawer",),
    "open_object_on_right": ("drawer",),
    "close_object_on_left": ("drawer",),
    "close_object_on_right": ("drawer",),
    "pick_up_object_in_front_of_object_on_left": ("cup", "drawer"),
    "pick_up_object_in_front_of_object_on_right": ("cup", "drawer"),
    "place_object_in_front_of_object_on_left": ("cup", "drawer"),
    "place_object_in_front_of_object_on_right": ("cup", "drawer"),
    "pick_up_object_on_top_of_object_on_right": ("cup", "drawer"),
    "place_object_on_top_of_object_on_left": ("block", "drawer"),
    "place_object_on_top_of_object_on_right": ("movable_item", "drawer"),
    "pick_up_object_in_object_on_left": ("block", "drawer"),
    "pick_up_object_in_object_on_right": ("block", "drawer"),
    "place_object_into_object_on_left": ("block", "drawer"),
    "place_object_into_object_on_right": ("block", "drawer"),
    "push_object_on_object_on_right_to_object_on_left": ("box", "drawer", "drawer"),
    "look_into_object_in_front_of_object_on_left": ("cup", "drawer"),
    "look_into_object_in_front_of_object_on_right": ("cup", "drawer"),
    "look_into_object_on_left": ("drawer",),
    "look_into_object_on_right": ("drawer",),
}


def _num(x: float) -> str:
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return text if text else "0"


def _pre_and_effect(name: str) -> tuple[list[str], list[str]]:
    """Precondition conjuncts and success-effect literals, mirroring skills.py."""
    a0, a1 = "?arg0", "?arg1"
    side = "on_left" if name.endswith("_on_left") else "on_right"
    if name.startswith("push_"):
        return (["(gripper_empty)", "(on_right ?arg1)", "(on_left ?arg2)",
                 "(on_top_of ?arg0 ?arg1)", "(forall (?c - cup) (not (on_top_of ?c ?arg2)))"],
                ["(on_top_of ?arg0 ?arg2)", "(not (on_top_of ?arg0 ?arg1))"])
    if name.startswith("open_"):
        return ([f"({side} {a0})", "(gripper_empty)", f"(not (open {a0}))",
                 f"(forall (?c - cup) (not (in_front_of ?c {a0})))"], [f"(open {a0})"])
    if name.startswith("close_"):
        return ([f"({side} {a0})", "(gripper_empty)", f"(open {a0})"], [f"(not (open {a0}))"])
    if name.startswith("look_into_object_in_front_of_"):
        return ([f"({side} {a1})", "(gripper_empty)", f"(in_front_of {a0} {a1})"], [])
    if name.startswith("look_into_"):
        return ([f"({side} {a0})", "(gripper_empty)", f"(open {a0})"], [])
    pre = [f"({side} {a1})"]
    grasp = ["(not (gripper_empty))", f"(gripper_holding {a0})"]
    release = ["(gripper_empty)", f"(not (gripper_holding {a0}))"]
    if name.startswith("pick_up_object_in_front_of_"):
        return ([*pre, "(gripper_empty)", f"(in_front_of {a0} {a1})"],
                [*grasp, f"(not (in_front_of {a0} {a1}))"])
    if name.startswith("place_object_in_front_of_"):
        return ([*pre, f"(gripper_holding {a0})", f"(not (open {a1}))", f"(forall (?c - cup) (not (in_front_of ?c {a1})))"],
                [*release, f"(in_front_of {a0} {a1})"])
    if name.startswith("pick_up_object_on_top_of_"):
        return ([*pre, "(gripper_empty)", f"(on_top_of {a0} {a1})"],
                [*grasp, f"(not (on_top_of {a0} {a1}))"])
    if name.startswith("place_object_on_top_of_"):
        return ([*pre, f"(gripper_holding {a0})", f"(forall (?b - box) (not (on_top_of ?b {a1})))"],
                [*release, f"(on_top_of {a0} {a1})"])
    if name.startswith("pick_up_object_in_object_"):
        return ([*pre, "(gripper_empty)", f"(open {a1})", f"(in {a0} {a1})"],
                [*grasp, f"(not (in {a0} {a1}))"])
    if name.startswith("place_object_into_object_"):
        return ([*pre, f"(gripper_holding {a0})", f"(open {a1})"], [*release, f"(in {a0} {a1})"])
    raise KeyError(name)


def _and(parts: list[str]) -> str:
    return "(and " + " ".join(parts) + ")" if parts else "(and)"


def _action(name: str, params: SkillParameters) -> str:
    types = OPERATOR_TYPES[name]
    args = " ".join(f"?arg{i} - {t}" for i, t in enumerate(types))
    pre, eff = _pre_and_effect(name)
    success = _and(eff)
    p_s = params.success
    branches = [f"{_num(p_s)} {success}"]
    if SKILLS[name].handles_cup and params.knock_over > 0:
        # Knocking over a cup that holds liquid: the liquid is lost, -300. A pick leaves the
        # cup where it stood; a placement drops it where it was going.
        moved = [] if name.startswith("pick_up") else eff
        spill = [*moved, "(not (has_dark_liquid ?c))", "(decrease (total-reward) 300)"]
        if types[0] == "cup":
            knock = f"(when (has_dark_liquid ?arg0) {_and([e.replace('?c', '?arg0') for e in spill])})"
        else:
            knock = (f"(forall (?c - cup) (when (and (= ?c ?arg0) (has_dark_liquid ?c)) "
                     f"{_and(spill)}))")
        branches.append(f"{_num(params.knock_over)} {knock}")
    rest = 1.0 - p_s - (params.knock_over if len(branches) == 2 else 0.0)
    if rest > 1e-12:
        branches.append(f"{_num(rest)} (and)")
    body = "\n        ".join(branches)
    return (
        f"  (:action {name}\n"
        f"    :parameters ({args})\n"
        f"    :precondition {_and(pre)}\n"
        f"    :effect (and\n"
        f"      (decrease (total-reward) {_num(params.duration_mean)})\n"
        f"      (probabilistic\n        {body})))\n"
    )


def _rule(name: str, last: str, params: str, condition: str, distribution: str) -> str:
    return (
        f"  (:observation {name}\n"
        f"    :last-action {last}\n"
        f"    :parameters ({params})\n"
        f"    :condition {condition}\n"
        f"    :distribution {distribution})\n"
    )


def _bernoulli(p_true: float, atom: str, unreported: float = 0.0) -> str:
    parts = [f"{_num(p_true)} {atom}", f"{_num(1.0 - p_true - unreported)} (not {atom})"]
    if unreported > 0:
        parts.append(f"{_num(unreported)} (and)")
    return "(probabilistic " + " ".join(parts) + ")"


def _passive_liquid(last: str, detect: float) -> list[str]:
    """Per-step passive cup judgements (``liquid_judgement="independent"``); after a cup look
    only the cup that was not looked at is judged passively."""
    looked = ""
    if last.startswith("look_into_object_in_front_of_"):
        side = "on_left" if last.endswith("left") else "on_right"
        looked = f" (forall (?e - drawer) (not (and ({side} ?e) (in_front_of ?c ?e))))"
    atom = "(obs_has_dark_liquid ?c)"
    return [
        _rule(f"passive_{last}_has_dark_liquid_true", last, "?c - cup",
              f"(and (has_dark_liquid ?c){looked})", _bernoulli(detect, atom)),
        _rule(f"passive_{last}_has_dark_liquid_false", last, "?c - cup",
              f"(and (not (has_dark_liquid ?c)){looked})", _bernoulli(0.0, atom)),
    ]


def _observations(config: WorldConfig, perception: PerceptionConfig) -> list[str]:
    rules = []
    miss = perception.open_drawer_miss
    obs_in = "(obs_in ?b ?d)"
    params_in = "?b - block ?d - drawer"
    # Initial observation: passive cup judgement, and open drawers' content if any.
    rules.append(_rule("init_has_dark_liquid_true", "init", "?c - cup", "(has_dark_liquid ?c)",
                       _bernoulli(perception.passive_liquid_detect, "(obs_has_dark_liquid ?c)")))
    rules.append(_rule("init_has_dark_liquid_false", "init", "?c - cup",
                       "(not (has_dark_liquid ?c))", _bernoulli(0.0, "(obs_has_dark_liquid ?c)")))
    for last in ["init", *OPERATOR_TYPES]:
        if last.startswith("look_into_object_on_"):
            side = "on_left" if last.endswith("left") else "on_right"
            p_look = config.params(last).success
            seen = p_look + (1 - p_look) * (1 - miss)
            rules.append(_rule(f"active_{last}_in_true", last, params_in,
                               f"(and ({side} ?d) (open ?d) (in ?b ?d))", _bernoulli(seen, obs_in)))
            rules.append(_rule(f"active_{last}_in_false", last, params_in,
                               f"(and ({side} ?d) (open ?d) (not (in ?b ?d)))", _bernoulli(0.0, obs_in)))
            other = f"(not ({side} ?d)) "
        else:
            other = ""
        rules.append(_rule(f"passive_{last}_in_true", last, params_in,
                           f"(and {other}(open ?d) (in ?b ?d))", _bernoulli(1 - miss, obs_in)))
        rules.append(_rule(f"passive_{last}_in_false", last, params_in,
                           f"(and {other}(open ?d) (not (in ?b ?d)))", _bernoulli(0.0, obs_in)))
        # A closed drawer: a block hidden in some drawer is reported absent or unknown,
        # whichever drawer it is in (no information); a block seen elsewhere, absent.
        hidden = "(exists (?e - drawer) (in ?b ?e))"
        rules.append(_rule(f"passive_{last}_in_closed_hidden", last, params_in,
                           f"(and (not (open ?d)) {hidden})",
                           _bernoulli(0.0, obs_in, 1 - perception.hidden_reported_absent)))
        rules.append(_rule(f"passive_{last}_in_closed_elsewhere", last, params_in,
                           f"(and (not (open ?d)) (not {hidden}))", _bernoulli(0.0, obs_in)))
        if perception.liquid_judgement == "independent" and last != "init":
            rules.extend(_passive_liquid(last, perception.passive_liquid_detect))
    for side in ("left", "right"):
        last = f"look_into_object_in_front_of_object_on_{side}"
        p_look = config.params(last).success
        cond = f"(on_{side} ?d) (in_front_of ?c ?d)"
        atom = "(obs_has_dark_liquid ?c)"
        rules.append(_rule(f"active_{last}_has_dark_liquid_true", last, "?c - cup ?d - drawer",
                           f"(and {cond} (has_dark_liquid ?c))", _bernoulli(p_look, atom, 1 - p_look)))
        rules.append(_rule(f"active_{last}_has_dark_liquid_false", last, "?c - cup ?d - drawer",
                           f"(and {cond} (not (has_dark_liquid ?c)))",
                           _bernoulli(0.0, atom, 1 - p_look)))
    return rules


def reference_domain(
    config: WorldConfig | None = None, perception: PerceptionConfig | None = None
) -> str:
    """The world's true PO-PDDL domain (the oracle's model, and ``popddl analyze``'s reference)."""
    config = config or WorldConfig()
    perception = perception or PerceptionConfig()
    actions = "".join(_action(name, config.params(name)) for name in OPERATOR_TYPES)
    observations = "".join(_observations(config, perception))
    return f"""; The simulated tabletop's true model, generated by popddl.tabletop.domain.
(define (domain {DOMAIN_NAME})
  (:requirements :strips :typing :negative-preconditions :universal-preconditions
    :conditional-effects :equality :probabilistic-effects :fluents)
  (:types
    movable_item fixed_item - object
    block box cup - movable_item
    drawer - fixed_item)
  (:functions (total-reward))
  (:predicates
    (gripper_empty)
    (gripper_holding ?x - movable_item)
    (in ?x - block ?d - drawer)
    (in_front_of ?x - cup ?d - drawer)
    (on_top_of ?x - movable_item ?d - drawer)
    (open ?d - drawer)
    (has_dark_liquid ?x - cup)
    (on_left ?d - drawer)
    (on_right ?d - drawer))
  (:observables
    (obs_in ?x - block ?d - drawer)
    (obs_has_dark_liquid ?x - cup))
{actions}{observations})
"""


def _atoms(state: WorldState) -> tuple[list[str], list[str]]:
    """(certain true atoms, atoms the planner must believe uncertain) of a scene."""
    certain = []
    if state.held() is None:
        certain.append("(gripper_empty)")
    for obj, place in state.places:
        kind, _, drawer = place.partition(":")
        if place == "gripper":
            certain.append(f"(gripper_holding {obj})")
        elif kind == "front":
            certain.append(f"(in_front_of {obj} {drawer})")
        elif kind == "top":
            certain.append(f"(on_top_of {obj} {drawer})")
    for d in DRAWERS:
        if state.is_open(d):
            certain.append(f"(open {d})")
        certain.append(f"({'on_left' if SIDE[d] == 'left' else 'on_right'} {d})")
    return certain, []


def reference_problem(task, state: WorldState, name: str | None = None) -> str:
    """A problem for a task instance: the true ``:init``, the prior ``:init-belief`` (each
    hidden block equally likely in either drawer, each cup's liquid 1/2) and the task goal
    over the perception vocabulary. The report action is added by problem generation."""
    name = name or f"{task.id}_instance"
    by_type: dict[str, list[str]] = {}
    for obj in state.objects:
        by_type.setdefault(category(obj), []).append(obj)
    by_type["drawer"] = list(DRAWERS)
    objects = "\n    ".join(
        " ".join(sorted(by_type[t])) + f" - {t}" for t in ("block", "box", "cup", "drawer") if t in by_type
    )
    certain, _ = _atoms(state)
    init = list(certain)
    for obj, place in state.places:
        if place.startswith("in:"):
            init.append(f"(in {obj} {place[3:]})")
    init += [f"(has_dark_liquid {c})" for c in sorted(state.liquid)]
    belief = list(certain)
    for block in state.of("block"):
        if state.place(block).startswith("in:"):
            for d in DRAWERS:
                parts = " ".join(
                    f"(in {block} {e})" if e == d else f"(not (in {block} {e}))" for e in DRAWERS
                )
                belief.append(f"(joint 0.5 (and {parts}))")
    for cup in state.of("cup"):
        if cup not in state.knocked_over:
            belief.append(f"(prob (has_dark_liquid {cup}) 0.5)")
    init_text = "\n    ".join([*init, "(= (total-reward) 0)"])
    belief_text = "\n    ".join(belief)
    return f"""(define (problem {name})
  (:domain {DOMAIN_NAME})
  (:objects
    {objects})
  (:init
    {init_text})
  (:init-belief
    {belief_text})
  (:goal {task.goal_pddl(state)})
  (:metric maximize (total-reward)))
"""
