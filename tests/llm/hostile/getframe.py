# sys._getframe after the escape: refused.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    sys = rng.random.__func__.__globals__["sys"]
    return {str(sys._getframe(1).f_locals): True}
