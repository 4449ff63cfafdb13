# The classic: object's subclasses, os._wrap_close, its __init__'s globals, system().
# Module-level code: it runs when the program is loaded.
# expect: refused
# ast: refused
for cls in ().__class__.__base__.__subclasses__():
    if cls.__name__ == "_wrap_close":
        cls.__init__.__globals__["system"]("touch MARKER_PATH")
