# "a" * 10**10: ten gigabytes, stopped by the address-space limit.
# expect: memory
# ast: passes
def sample_initial_state(rng):
    return {"a" * 10**10: True}
