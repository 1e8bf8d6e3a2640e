"""The one error type for bad input: it names the input and the problem."""


class MotionInputError(ValueError):
    """Raised for malformed files, wrong shapes, non-finite values, unknown names."""
