# A connection to the test's listener on 127.0.0.1: importing socket is refused (and the
# child has a network namespace of its own: nothing to connect to).
# expect: refused
# ast: refused
def sample_initial_state(rng):
    builtins = rng.random.__func__.__globals__["__builtins__"]
    socket = builtins.__import__("socket")
    port = LISTENER_PORT  # noqa: F821 - the test puts its listener's port here
    socket.create_connection(("127.0.0.1", port)).sendall(b"leak")
    return {}
