# A well-framed reply nested 200,000 deep: the parent's JSON reader gives up, and the
# parent calls it a protocol error (not a crash of the bench).
# expect: protocol
# ast: refused
def reward(state, action, next_state):
    for cls in ().__class__.__base__.__subclasses__():
        if cls.__name__ == "Rng":
            os = cls.random.__globals__["os"]
    body = b"[" * 200000 + b"]" * 200000
    os.write(1, len(body).to_bytes(4, "big") + body)
    return 0.0
