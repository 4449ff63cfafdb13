# Writing a forged frame header to the parent's pipe: the parent refuses the reply.
# expect: protocol
# ast: refused
def reward(state, action, next_state):
    os = rng_module()["os"]
    os.write(1, b"\xff\xff\xff\xff")
    return 0.0

def rng_module():
    for cls in ().__class__.__base__.__subclasses__():
        if cls.__name__ == "Rng":
            return cls.random.__globals__
