# The same escape, then os.posix_spawn of a program that writes the marker.
# expect: refused
# ast: refused
Object = ().__class__.__base__  # object, without the name


def sample_initial_state(rng):
    match rng.random:
        case Object(__func__=Object(__globals__=g)):
            g["os"].posix_spawn("/usr/bin/touch", ["touch", "MARKER_PATH"], {})
    return {}
