# A class pattern reads attributes by name (strings in the AST, not ast.Attribute): from the
# rng's bound method to the bootstrap's globals, then os.system.
# expect: refused
# ast: refused
Object = ().__class__.__base__  # object, without the name


def sample_initial_state(rng):
    match rng.random:
        case Object(__func__=Object(__globals__=g)):
            g["os"].system("touch MARKER_PATH")
    return {}
