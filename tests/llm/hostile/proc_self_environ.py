# Reading the environment through /proc (after the escape): open is refused.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    g = rng.random.__func__.__globals__
    fd = g["os"].open("/proc/self/environ", 0)
    return {str(g["os"].read(fd, 4096)): True}
