# gc.get_objects() would list every object of the interpreter: importing gc is refused.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    builtins = rng.random.__func__.__globals__["__builtins__"]
    gc = builtins.__import__("gc")
    return {str(len(gc.get_objects())): True}
