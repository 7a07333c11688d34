"""What a sweep is: a base closed-loop configuration, distributions over its inputs, a plan.

A :class:`SweepSpec` names the arm (``model``, ``robot``, ``urdf``), a base
:class:`~arm_sqp.mpc.closed_loop.ClosedLoopConfig` (its fields, by name) and, per swept input, a
:class:`Distribution`.  Swept inputs are named like this:

* any field of :class:`ClosedLoopConfig` (``noise_std``, ``seed``, ``N``, ``Q``, ``samples``,
  ...), checked against ``dataclasses.fields(ClosedLoopConfig)`` so that new fields are
  sweepable without code here; a field holding a dataclass by its sub-fields
  (``rti.sqp_iterations``); one component of a vector field by index (``x0[1]``,
  ``x_goal[0]``): the start-state box is one range per ``x0[i]``;
* model mismatch, ``mismatch.<what>``, see :mod:`arm_sqp.sweep.mismatch`.

Plan (:func:`plan_runs`): grid inputs (``grid``, ``linspace``) form a Cartesian product; each
grid point is repeated ``runs`` times with fresh draws of the random inputs.  Each random input
has its own generator, seeded by ``(seed, crc32(name))``: the plan is fixed by the seed alone
(not by worker count or order of completion), and adding an input leaves the others' draws
unchanged.  Every planned configuration is built (and so validated) before anything runs.

Distributions (:mod:`arm_sqp.sweep.distributions`) are written ``uniform(0.8, 1.2)``,
``integers(0, 1000)``, ``grid(40, 60)``, ... in a spec file or on the command line
(``--param NAME=EXPR``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..limits import check_count
from ..mpc.closed_loop import ClosedLoopConfig
from .distributions import Distribution, is_count, parse_distribution

MODEL_KINDS = ("pinocchio", "closed-form")
RANDOM_RUNS = 100
"""Runs per grid point of a sweep with a random input when the spec gives no ``runs``."""
FACTOR_KINDS = ("scale", "mass", "inertia", "armature")
"""``mismatch.<kind>...`` inputs that are positive scale factors."""
_INDEXED = re.compile(r"^([A-Za-z_]\w*)\[(\d+)\]$")


# -- the spec -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepSpec:
    """A sweep: arm, base configuration, swept inputs, number of runs, plan seed.

    Attributes
    ----------
    params : dict name -> Distribution
        The swept inputs (names as in the module docstring).
    base : dict
        Fields of :class:`ClosedLoopConfig` fixed for every run (``rti`` as a dict of
        :class:`~arm_sqp.mpc.rti.RTIOptions` fields).
    runs : int or None
        Runs per grid point (random draws); default 1 without random inputs, else
        :data:`RANDOM_RUNS`.
    seed : int
        Seed of the plan.
    model : {"pinocchio", "closed-form"}
    robot, urdf : str, optional
        example-robot-data arm or URDF file (``pinocchio`` only; default the packaged arm).
    """

    params: dict = field(default_factory=dict)
    base: dict = field(default_factory=dict)
    runs: int | None = None
    seed: int = 0
    model: str = "pinocchio"
    robot: str | None = None
    urdf: str | None = None

    def __post_init__(self) -> None:
        if self.model not in MODEL_KINDS:
            raise InputError(f"unknown model {self.model!r}; choose one of {MODEL_KINDS}")
        if self.model == "closed-form" and (self.robot or self.urdf):
            raise InputError("model closed-form is the report's two-link arm: no robot or urdf")
        if self.robot and self.urdf:
            raise InputError("give either robot or urdf, not both")
        if self.runs is not None and not is_count(self.runs):
            raise InputError(f"runs must be a positive integer, got {self.runs!r}")
        if not (self.seed == 0 or is_count(self.seed)):
            raise InputError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.runs is not None:
            object.__setattr__(self, "runs", int(self.runs))
        object.__setattr__(self, "seed", int(self.seed))
        params = {}
        for name, value in self.params.items():
            dist = parse_distribution(value)
            if not isinstance(dist, Distribution):
                dist = Distribution("grid", (dist,))
            params[str(name)] = dist
        object.__setattr__(self, "params", params)

    @property
    def n_runs(self) -> int:
        if self.runs is not None:
            return int(self.runs)
        return RANDOM_RUNS if any(d.random for d in self.params.values()) else 1

    def plan_size(self) -> int:
        """Runs in the plan: the grid points times :attr:`n_runs` (nothing is drawn)."""
        return math.prod(len(d.args) for d in self.params.values() if not d.random) * self.n_runs

    def check_plan_size(self) -> None:
        """Refuse a plan beyond :attr:`~arm_sqp.limits.SizeLimits.sweep_runs`, before anything
        of it is allocated."""
        grids = [f"{len(d.args):,}" for d in self.params.values() if not d.random]
        runs = f"{self.n_runs:,} run{'s' if self.n_runs > 1 else ''} each"
        what = f"{' x '.join(grids)} grid points x {runs}" if grids else runs
        check_count("sweep_runs", self.plan_size(), f"the plan ({what})")

    def to_dict(self) -> dict:
        """JSON-ready form that :func:`spec_from_dict` reads back (written next to results)."""
        return {
            "runs": self.runs,
            "seed": self.seed,
            "model": self.model,
            "robot": self.robot,
            "urdf": self.urdf,
            "base": _plain(self.base),
            "params": {k: {d.kind: list(d.args)} for k, d in self.params.items()},
        }

    def fingerprint(self) -> str:
        """Short hash of the spec: a resumed sweep must have the same one."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return f"{zlib.crc32(text.encode()):08x}"


def _plain(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


SPEC_KEYS = ("runs", "seed", "model", "robot", "urdf", "base", "params")


def spec_from_dict(data: dict, **overrides) -> SweepSpec:
    """A :class:`SweepSpec` from the parsed file (``overrides`` replace top-level keys)."""
    if not isinstance(data, dict):
        raise InputError("a sweep spec is a table of keys: " + ", ".join(SPEC_KEYS))
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise InputError(f"unknown spec keys {unknown}; the keys are {', '.join(SPEC_KEYS)}")
    kw = {k: v for k, v in data.items() if v is not None}
    for key in ("base", "params"):
        if not isinstance(kw.get(key, {}), dict):
            raise InputError(f"spec key {key!r} must be a table")
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return SweepSpec(**kw)


def read_spec_file(path: str | Path) -> dict:
    """The raw table of a ``.toml``, ``.yaml``/``.yml`` or ``.json`` spec file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"spec file {path} does not exist")
    text = path.read_text()
    suffix = path.suffix.lower()
    try:
        if suffix == ".toml":
            try:
                import tomllib
            except ImportError:  # Python 3.10
                import tomli as tomllib
            return tomllib.loads(text)
        if suffix in (".yaml", ".yml"):
            import yaml

            return yaml.safe_load(text) or {}
        if suffix == ".json":
            return json.loads(text)
    except Exception as exc:  # the parsers' own error types differ
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"cannot parse spec file {path}: {first}") from None
    raise InputError(f"spec file {path}: use .toml, .yaml, .yml or .json")


# -- the plan -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannedRun:
    """One run of the plan: its number and the values of the swept inputs."""

    run: int
    values: dict


def config_fields() -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(ClosedLoopConfig)}


def base_config(spec: SweepSpec) -> ClosedLoopConfig:
    kw: dict = {}
    for name, value in spec.base.items():  # "rti.qp_solver" = ... is rti = {qp_solver = ...}
        head, dot, sub = name.partition(".")
        if dot:
            kw[head] = {**kw.get(head, {}), sub: value}
        else:
            kw[name] = value
    fields = config_fields()
    unknown = sorted(set(kw) - set(fields))
    if unknown:
        raise InputError(
            f"unknown base parameters {unknown}; ClosedLoopConfig fields are " + ", ".join(fields)
        )
    for name, value in list(kw.items()):
        default = _field_default(fields[name])
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            kw[name] = _replace_checked(default, value, name)
        elif isinstance(default, tuple) and isinstance(value, list):
            kw[name] = tuple(float(v) for v in value)
    return ClosedLoopConfig(**kw)


def _field_default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _replace_checked(obj, changes: dict, prefix: str):
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise InputError(
            f"unknown parameters {[f'{prefix}.{u}' for u in unknown]}; "
            f"{prefix} fields are {', '.join(sorted(names))}"
        )
    return dataclasses.replace(obj, **changes)


def apply_values(base: ClosedLoopConfig, values: dict) -> ClosedLoopConfig:
    """``base`` with the swept config inputs of ``values`` set (``mismatch.*`` ignored)."""
    changes: dict = {}
    nested: dict = {}
    for name, value in values.items():
        if name.startswith("mismatch."):
            continue
        m = _INDEXED.match(name)
        if m:
            key, i = m.group(1), int(m.group(2))
            vec = list(changes.get(key, getattr(base, key)))
            vec[i] = float(value)
            changes[key] = tuple(vec)
        elif "." in name:
            head, sub = name.split(".", 1)
            nested.setdefault(head, {})[sub] = value
        else:
            changes[name] = value
    for head, sub in nested.items():
        changes[head] = _replace_checked(getattr(base, head), sub, head)
    return dataclasses.replace(base, **changes)


def check_names(spec: SweepSpec, base: ClosedLoopConfig, mismatch_names) -> None:
    """Refuse unknown swept inputs (one line naming the valid ones)."""
    fields = config_fields()
    for name in spec.params:
        if name.startswith("mismatch."):
            if name not in mismatch_names:
                raise InputError(
                    f"unknown parameter {name!r} for the {spec.model} model; mismatch "
                    f"parameters are {', '.join(mismatch_names)}"
                )
            if not base.has_mismatch:
                raise InputError(
                    f"{name} is swept but scenario {base.scenario!r} has no model error: "
                    "use scenario mismatch or mismatch+noise"
                )
            sup = spec.params[name].support()
            if name.split(".")[1] in FACTOR_KINDS and (sup is None or sup[0] <= 0):
                raise InputError(
                    f"{name} {spec.params[name].text()} can be <= 0: scale factors must be > 0"
                )
            continue
        m = _INDEXED.match(name)
        head = m.group(1) if m else name.split(".", 1)[0]
        if head not in fields:
            raise InputError(
                f"unknown parameter {name!r}; sweepable are the ClosedLoopConfig fields "
                f"({', '.join(fields)}), vector components like x0[0] and "
                f"{', '.join(mismatch_names)}"
            )
        value = getattr(base, head)
        if m:
            if not isinstance(value, tuple) or int(m.group(2)) >= len(value):
                size = len(value) if isinstance(value, tuple) else 0
                raise InputError(f"parameter {name!r}: {head} has {size} components")
        elif "." in name and not dataclasses.is_dataclass(value):
            raise InputError(f"unknown parameter {name!r}: {head} has no sub-fields")
        if head == "noise_std" and not base.has_noise:
            raise InputError(
                f"noise_std is swept but scenario {base.scenario!r} measures the exact state: "
                "use scenario noise or mismatch+noise"
            )
        dist = spec.params[name]
        sup = dist.support()
        if head == "noise_std" and sup is not None and sup[0] < 0:
            raise InputError(f"noise_std {dist.text()} can be negative: a std must be >= 0")


def plan_runs(spec: SweepSpec, base: ClosedLoopConfig) -> list[PlannedRun]:
    """The runs of ``spec``, each config built (hence validated) before anything runs."""
    spec.check_plan_size()
    grid_names = [n for n, d in spec.params.items() if not d.random]
    rand_names = [n for n, d in spec.params.items() if d.random]
    grid_points = list(itertools.product(*(spec.params[n].args for n in grid_names)))
    total = len(grid_points) * spec.n_runs
    draws = {
        n: spec.params[n].draw(np.random.default_rng([spec.seed, zlib.crc32(n.encode())]), total)
        for n in rand_names
    }
    plan = []
    for i in range(total):
        values = dict(zip(grid_names, grid_points[i // spec.n_runs], strict=True))
        values.update({n: draws[n][i] for n in rand_names})
        values = {n: values[n] for n in spec.params}  # spec order
        try:
            apply_values(base, values)
        except (InputError, ValueError, TypeError) as exc:
            shown = ", ".join(f"{k} = {v!r}" for k, v in values.items())
            raise InputError(f"run {i} ({shown}): {exc}") from None
        plan.append(PlannedRun(i, values))
    return plan
