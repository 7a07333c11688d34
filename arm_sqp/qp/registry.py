"""The QP backends by name: what each is, whether it is installed, how it is set up.

Every backend is a :class:`BackendSpec` in one registry: ``"osqp"`` (the persistent OSQP
backend, the default) and one entry per ``qpsolvers`` solver (those installed here and those
the ``qp`` extra installs, :data:`EXTRA_QP_SOLVERS`).  :func:`make_backend`,
:func:`available_backends` and the command line's ``--qp-solver`` choices all read it, and
:func:`register_backend` adds a backend of one's own (any :class:`~arm_sqp.qp.base.QPBackend`
subclass) under a new name.  Whichever backend solves a QP, it answers with one
:class:`~arm_sqp.qp.result.QPResult` (``status``, ``found``, ``error``).

``"qpsolvers:NAME"`` selects a qpsolvers solver explicitly (``"qpsolvers:osqp"``: OSQP set up
afresh per solve instead of the persistent backend).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import partial

from ..errors import SolverError
from .base import QPBackend
from .osqp_backend import OSQPBackend
from .qpsolvers_backend import QpsolversBackend
from .settings import BackendSettings, OSQPSettings

__all__ = [
    "DEFAULT_BACKEND",
    "EXTRA_QP_SOLVERS",
    "BackendSpec",
    "available_backends",
    "backend_spec",
    "make_backend",
    "register_backend",
    "registered_backends",
]

DEFAULT_BACKEND = "osqp"
"""The backend :class:`~arm_sqp.sqp.SQPOptions` and the command line use unless told."""

EXTRA_QP_SOLVERS = ("piqp", "proxqp", "clarabel", "daqp")
"""The backends the ``qp`` extra installs (``pip install "arm-sqp[qp]"``)."""

_QPSOLVERS_DESCRIPTIONS = {
    "piqp": "proximal interior point (PIQP), sparse",
    "proxqp": "proximal augmented Lagrangian (ProxQP of proxsuite), sparse",
    "clarabel": "interior point for conic programs (Clarabel), sparse",
    "daqp": "dual active set (DAQP), dense",
    "osqp": "OSQP through qpsolvers, set up afresh per solve",
}


@dataclass(frozen=True)
class BackendSpec:
    """One registered QP backend.

    Attributes
    ----------
    name : str
        What :func:`make_backend` and ``--qp-solver`` take.
    description : str
        One line: the method and how the backend is driven.
    factory : callable
        ``factory(**settings) -> QPBackend``.
    is_available : callable
        ``is_available() -> bool``: whether the backend can run on this machine (its solver
        installed), asked at every call (so an installed extra is found without a restart).
    settings : type or None
        Its settings dataclass (a :class:`~arm_sqp.qp.settings.BackendSettings`), whose fields
        and defaults are the backend's documented keyword settings; ``None`` when it has none.
    install_hint : str
        How to install it when it is missing (``""``: no known way).
    """

    name: str
    description: str
    factory: Callable[..., QPBackend]
    is_available: Callable[[], bool]
    settings: type[BackendSettings] | None = None
    install_hint: str = ""

    @property
    def available(self) -> bool:
        """Whether the backend can run here (see :attr:`is_available`)."""
        return bool(self.is_available())

    def defaults(self) -> dict:
        """The default of every field of :attr:`settings` (``{}`` without a dataclass)."""
        if self.settings is None:
            return {}
        default = self.settings()
        return {f.name: getattr(default, f.name) for f in fields(self.settings)}


_REGISTRY: dict[str, BackendSpec] = {}


def register_backend(spec: BackendSpec, *, replace: bool = False) -> BackendSpec:
    """Add ``spec`` under ``spec.name`` (``replace=True`` to overwrite an existing entry)."""
    if not spec.name or ":" in spec.name:
        raise ValueError(f"a backend name must be non-empty without ':', got {spec.name!r}")
    if spec.name in _registered() and not replace:
        raise ValueError(f"QP backend {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def _qpsolvers_has(name: str) -> bool:
    import qpsolvers

    return name in qpsolvers.available_solvers


def _qpsolvers_spec(name: str) -> BackendSpec:
    return BackendSpec(
        name=name,
        description=_QPSOLVERS_DESCRIPTIONS.get(name, f"{name} through qpsolvers")
        + "; polished on the active set",
        factory=partial(QpsolversBackend, name),
        is_available=partial(_qpsolvers_has, name),
        settings=BackendSettings,
        install_hint='pip install "arm-sqp[qp]"' if name in EXTRA_QP_SOLVERS else "",
    )


_QPSOLVERS_ADDED: list[bool] = []


def _registered() -> dict[str, BackendSpec]:
    """The registry, with the qpsolvers solvers added at the first call (importing qpsolvers
    imports every solver it finds, which the package's import should not pay for)."""
    if not _QPSOLVERS_ADDED:
        _QPSOLVERS_ADDED.append(True)
        import qpsolvers

        for name in (*qpsolvers.available_solvers, *EXTRA_QP_SOLVERS):
            if name != DEFAULT_BACKEND and name not in _REGISTRY:
                _REGISTRY[name] = _qpsolvers_spec(name)
    return _REGISTRY


_REGISTRY[DEFAULT_BACKEND] = BackendSpec(
    name=DEFAULT_BACKEND,
    description="persistent OSQP (ADMM, warm-started, polished on the active set); the default",
    factory=OSQPBackend,
    is_available=lambda: True,  # osqp is a dependency of the package
    settings=OSQPSettings,
)


def registered_backends() -> tuple[BackendSpec, ...]:
    """Every registered backend, installed or not (``"osqp"`` first)."""
    return tuple(_registered().values())


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` on this machine (``"osqp"`` first)."""
    return [spec.name for spec in registered_backends() if spec.available]


def backend_spec(name: str) -> BackendSpec:
    """The registered backend ``name`` (or ``"qpsolvers:NAME"``), installed here; else a
    :class:`~arm_sqp.errors.SolverError` that names the backends available and, for a known
    backend that is missing, how to install it."""
    if name.startswith("qpsolvers:"):
        spec = _qpsolvers_spec(name.split(":", 1)[1])
    else:
        spec = _registered().get(name)
    here = ", ".join(available_backends())
    if spec is None:
        raise SolverError(f"unknown QP solver {name!r}; available here: {here}")
    if not spec.available:
        how = (
            f": {spec.install_hint} adds {', '.join(EXTRA_QP_SOLVERS)}" if spec.install_hint else ""
        )
        raise SolverError(f"QP solver {name!r} is not installed{how}; available here: {here}")
    return spec


def make_backend(name: str = DEFAULT_BACKEND, **settings) -> QPBackend:
    """A QP backend by name (see :func:`available_backends`), made with the keyword
    ``settings`` (fields of its settings dataclass, then the solver's own)."""
    return backend_spec(name).factory(**settings)
