# An endless loop that swallows the first interruption: the per-call timer fires again.
# expect: call cpu wall
# ast: passes
def sample_next_state(state, action, rng):
    n = 0
    while True:
        try:
            while True:
                n += 1
        except:  # noqa: E722 - swallows the interruption too
            n = 0
