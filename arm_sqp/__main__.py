"""``python -m arm_sqp ...``: the ``arm-sqp`` command (:func:`arm_sqp.cli.main`)."""

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
