"""Exceptions raised by the simulator."""


class DivergenceError(FloatingPointError):
    """The state became non-finite or absurdly large during integration.

    The system is left at the last finite state. Attributes: ``t`` (s), the time of the last good
    state; ``method``; ``dt`` (s); ``bound``, a text naming the stability bound that was crossed
    when one is known.
    """

    def __init__(self, message: str, *, t: float, method: str, dt: float, bound: str = "") -> None:
        super().__init__(message)
        self.t = t
        self.method = method
        self.dt = dt
        self.bound = bound


class ForceFieldError(RuntimeError):
    """A user ``ForceField`` function raised an exception during a step.

    The exception cannot cross the compiled callback, so the step is stopped (the system is left
    at the last finite state) and this is raised instead, chained (``__cause__``) to the
    function's own exception where calling it again at that state reproduces it. Attribute
    ``t`` (s): the time of that state.
    """

    def __init__(self, message: str, *, t: float) -> None:
        super().__init__(message)
        self.t = t
