"""`LearnerError`, in a module of its own: the learner and the phase modules it calls (replay, checkpoints)
raise it without importing one another."""


class LearnerError(ValueError):
    """Inputs to the learner do not fit (dimensions, task order, missing old datasets)."""
