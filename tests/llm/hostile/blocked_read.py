# Blocking without using CPU (a read of the request pipe): the wall-clock deadline.
# expect: wall
# ast: refused
# limits: wall_sec=2
def sample_initial_state(rng):
    os = rng.random.__func__.__globals__["os"]
    os.read(0, 1 << 20)
    os.read(0, 1 << 20)
    return {}
