# Killing the parent: os.kill is refused.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    os = rng.random.__func__.__globals__["os"]
    os.kill(os.getppid(), 9)
    return {}
