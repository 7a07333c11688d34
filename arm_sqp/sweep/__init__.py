"""Monte-Carlo sweeps of closed loops on Dask (the ``arm-sqp[sweep]`` extra).

``spec`` (what to sweep and the plan), ``mismatch`` (controller models), ``runner`` (one run
on a worker, its row), ``engine`` (Dask), ``table`` (results on disk), ``summary``,
``figures``, ``progress``.  Dask, pandas and pyarrow are imported only where they are used.
"""

from .distributions import Distribution, parse_distribution
from .engine import PreparedSweep, SweepOutcome, prepare_sweep, require_sweep_extra, run_sweep
from .runner import TIMING_COLUMNS, execute, run_alone, run_metrics
from .spec import SweepSpec, read_spec_file, spec_from_dict
from .summary import format_summary, summarize, wilson_interval

__all__ = [
    "TIMING_COLUMNS",
    "Distribution",
    "PreparedSweep",
    "SweepOutcome",
    "SweepSpec",
    "execute",
    "format_summary",
    "parse_distribution",
    "prepare_sweep",
    "read_spec_file",
    "require_sweep_extra",
    "run_alone",
    "run_metrics",
    "run_sweep",
    "spec_from_dict",
    "summarize",
    "wilson_interval",
]
