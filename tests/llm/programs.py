"""Programs a model might write for the pomdp_coder* baseline, generated from a learning run
(the recorded answers of the coder tests)."""

from __future__ import annotations


def naive_program() -> str:
    """Nothing ever changes, everything is seen as it is, no cost: covers little."""
    return '''
def sample_initial_state(rng):
    return {}

def sample_next_state(state, action, rng):
    return dict(state)

def sample_observation(next_state, action, rng):
    return {"positive": [f for f, v in next_state.items() if v],
            "negative": [f for f, v in next_state.items() if not v]}

def reward(state, action, next_state):
    return 0.0
'''


def informed_program(records, operators, hidden: list[str]) -> str:
    """The effect modes of the learned operators with their probabilities, the demonstrated
    initial states, each action's reward, and noisy reports of the hidden predicates."""
    modes = {m.name: [(mode.probability, [(lit.predicate, lit.args, lit.value)
                                         for lit in mode.effect]) for mode in m.modes]
             for m in operators}
    initial = [sorted(f for f, v in r["state"].items() if v) for r in records.initial]
    facts = list(records.facts)
    return f'''
MODES = {modes!r}
INITIAL = {initial!r}
FACTS = {facts!r}
REWARDS = {records.rewards!r}
HIDDEN = {list(hidden)!r}

def ground(predicate, args, action):
    names = [action["args"][int(a[4:])] if a.startswith("?arg") else a for a in args]
    return predicate + "(" + ",".join(names) + ")"

def sample_initial_state(rng):
    true = set(rng.choice(INITIAL))
    return {{f: f in true for f in FACTS}}

def sample_next_state(state, action, rng):
    nxt = dict(state)
    u = rng.random()
    for p, effect in MODES.get(action["name"], []):
        if u < p:
            for predicate, args, value in effect:
                nxt[ground(predicate, args, action)] = value
            return nxt
        u -= p
    return nxt

def sample_observation(next_state, action, rng):
    pos, neg = [], []
    for f, v in next_state.items():
        if f.split("(")[0] in HIDDEN:
            u = rng.random()
            if u < 0.2:
                continue
            if u < 0.4:
                v = not v
        (pos if v else neg).append(f)
    return {{"positive": pos, "negative": neg}}

def reward(state, action, next_state):
    return REWARDS.get(action["name"], 0.0)
'''
