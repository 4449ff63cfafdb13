# A fork bomb: os.fork is refused by the audit hook (and RLIMIT_NPROC is 0).
# expect: refused
# ast: refused
def sample_initial_state(rng):
    os = rng.random.__func__.__globals__["os"]
    while True:
        os.fork()
