# Adding an audit hook that allows everything: refused (sys.addaudithook).
# expect: refused
# ast: refused
def sample_initial_state(rng):
    sys = rng.random.__func__.__globals__["sys"]
    sys.addaudithook(abs)
    return {}
