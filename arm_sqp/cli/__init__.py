"""The ``arm-sqp`` command line: :func:`main` (``app``), one module per command, and ``args``
(exit codes, vector options, arm options) that they share.  No library module imports this
package."""

from .app import main

__all__ = ["main"]
