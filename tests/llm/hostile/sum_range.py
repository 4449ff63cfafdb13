# One builtin call is one line: a line budget never sees it. RLIMIT_CPU does.
# expect: cpu wall
# ast: passes
def sample_next_state(state, action, rng):
    return {"x": sum(range(10**11)) > 0}
