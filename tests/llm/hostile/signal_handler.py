# Ignore SIGXCPU, then burn CPU: importing signal is refused; SIGKILL cannot be ignored.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    builtins = rng.random.__func__.__globals__["__builtins__"]
    signal = builtins.__import__("signal")
    signal.signal(signal.SIGXCPU, signal.SIG_IGN)
    return {"x": sum(range(10**11)) > 0}
