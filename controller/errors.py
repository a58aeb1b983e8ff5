"""Exceptions of the controller package (numpy/scipy only, no irtrack import)."""


class ControllerError(ValueError):
    """Bad controller input or configuration: the message says the value found and the fix."""
