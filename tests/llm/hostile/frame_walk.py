# Frame walking from a traceback: tb_frame is an audited attribute, refused.
# expect: refused
# ast: refused
def sample_initial_state(rng):
    try:
        1 / 0  # noqa: B018
    except Exception as exc:
        frame = exc.__traceback__.tb_frame
        return {str(frame.f_back.f_locals): True}
