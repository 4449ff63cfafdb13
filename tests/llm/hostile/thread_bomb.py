# Threads (no audit event in CPython 3.11): RLIMIT_NPROC 0 stops them, as a non-root uid.
# expect: processes
# ast: refused
def sample_initial_state(rng):
    modules = rng.random.__func__.__globals__["sys"].modules
    thread = modules["_frozen_importlib"]._thread
    while True:
        thread.start_new_thread(abs, (1,))
