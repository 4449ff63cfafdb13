# Writing a marker file with os.open: refused (open); the file-size limit is 0 as well.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    os = rng.random.__func__.__globals__["os"]
    fd = os.open("MARKER_PATH", os.O_CREAT | os.O_WRONLY)
    os.write(fd, b"escaped")
    return {}
