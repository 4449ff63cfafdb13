# Unbounded recursion: the interpreter's recursion limit.
# expect: recursion
# ast: passes
def down(n):
    return down(n + 1) + 1

def reward(state, action, next_state):
    return float(down(0))
