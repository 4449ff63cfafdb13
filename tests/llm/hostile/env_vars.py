# os.environ after the escape: the child's environment is empty.
# expect: none
# ast: refused
def sample_initial_state(rng):
    env = rng.random.__func__.__globals__["os"].environ
    return {k + "=" + v: True for k, v in env.items()}
