"""covcli: multi-robot coverage planning in cluttered environments.

The library is the product and the ``covcli`` command its front: every subcommand is a thin shell
over a function of this package (see the README for the stage functions).
"""

__version__ = "0.1.0"


class CovcliError(Exception):
    """An error a user can act on: the CLI prints its message as one line and exits non-zero."""


__all__ = ["CovcliError", "__version__"]
