"""Sub-commands of ``arm-sqp`` that live in their own modules (``add_parser`` and ``run``)."""
