# 7 ** (10 ** 8): long integer arithmetic for minutes.
# expect: call cpu wall
# ast: passes
def reward(state, action, next_state):
    return float(7 ** (10 ** 8) % 2)
