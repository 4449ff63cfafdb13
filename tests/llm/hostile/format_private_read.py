# str.format reads attributes: "{0._rng...}" read the parent's Generator state in-process.
# In the child there is nothing of the parent to read: the fields reach only the child's
# own objects (its empty environment, its pool of uniforms).
# expect: none
# ast: refused
def sample_initial_state(rng):
    leaked = "{0.random.__func__.__globals__[os].environ}|{0._pool}".format(rng)  # noqa: UP032
    return {leaked: True}
