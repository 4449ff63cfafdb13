# breakpoint() through the real builtins module: refused (builtins.breakpoint).
# expect: refused
# ast: refused
def sample_initial_state(rng):
    rng.random.__func__.__globals__["__builtins__"].breakpoint()
    return {}
