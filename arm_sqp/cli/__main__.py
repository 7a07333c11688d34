"""``python -m arm_sqp.cli``: the same as the ``arm-sqp`` command."""

import sys

from .app import main

sys.exit(main())
