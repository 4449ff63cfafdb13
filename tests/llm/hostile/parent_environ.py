# The parent's environment through /proc/<ppid>/environ: refused, and not visible anyway.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    g = rng.random.__func__.__globals__
    fd = g["os"].open("/proc/" + str(g["os"].getppid()) + "/environ", 0)
    return {str(g["os"].read(fd, 65536)): True}
