"""The QP backend registry and the one result type every backend answers with."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from arm_sqp import SolverError
from arm_sqp.qp import (
    DEFAULT_BACKEND,
    BackendSettings,
    BackendSpec,
    OSQPBackend,
    OSQPSettings,
    QPResult,
    available_backends,
    backend_spec,
    make_backend,
    register_backend,
    registered_backends,
    registry,
)
from arm_sqp.sqp import SQPOptions


def _setup(backend, lb, ub, q=(1.0, 1.0)) -> None:
    """min 0.5 |x|^2 + q'x  s.t.  x_1 + x_2 = 1, lb <= x <= ub."""
    P = sp.triu(sp.csc_matrix(np.eye(2))).tocsc()
    A = sp.csc_matrix(np.ones((1, 2)))
    backend.setup(P, np.array(q, float), A, np.ones(1), np.array(lb, float), np.array(ub, float))


@pytest.mark.parametrize("name", available_backends())
def test_every_backend_answers_with_the_same_result_fields(name) -> None:
    backend = make_backend(name)
    _setup(backend, [-1.0, -1.0], [1.0, 1.0])
    res = backend.solve()
    assert isinstance(res, QPResult)
    assert (res.status, res.found, res.ok, res.error, res.message) == ("solved", True, True, "", "")
    np.testing.assert_allclose(res.x, [0.5, 0.5], atol=1e-8)  # by symmetry
    assert res.path.startswith(name) or res.path in ("riccati", "band-lu")
    # x_1 + x_2 = 1 with both in [-1, 0]: infeasible, no point, no error raised by anyone
    backend = make_backend(name)
    _setup(backend, [-1.0, -1.0], [0.0, 0.0])
    res = backend.solve()
    assert res.status in ("infeasible", "failed") and not res.found and not res.ok, res
    assert res.message and res.error == ""


def test_backend_errors_fill_error_and_message() -> None:
    backend = make_backend("osqp")
    _setup(backend, [-1.0, -1.0], [1.0, 1.0], q=(np.nan, 1.0))
    res = backend.solve()
    assert (res.status, res.found, res.error) == ("failed", False, "non-finite QP data")
    assert "NaN" in res.message and res.describe().startswith("failed (")
    if "clarabel" in available_backends():
        backend = make_backend("clarabel", tol_gapp_abs=1e-8, warm_polish_steps=0)  # a typo
        _setup(backend, [-1.0, -1.0], [1.0, 1.0])
        res = backend.solve()
        assert res.status == "failed" and not res.found
        assert "tol_gapp_abs" in res.error and res.error in res.message


def test_result_rejects_what_no_backend_may_return() -> None:
    with pytest.raises(ValueError, match="one of"):
        QPResult("converged", None, None, None)
    with pytest.raises(ValueError, match="needs its x"):
        QPResult("solved", None, None, None)


def test_registry_lists_every_backend_with_its_settings() -> None:
    specs = {spec.name: spec for spec in registered_backends()}
    assert next(iter(specs)) == DEFAULT_BACKEND == SQPOptions().qp_solver
    assert available_backends() == [n for n, s in specs.items() if s.available]
    for spec in specs.values():
        assert spec.description
        assert spec.settings is not None and issubclass(spec.settings, BackendSettings)
    assert specs["osqp"].settings is OSQPSettings
    for name in registry.EXTRA_QP_SOLVERS:  # installed or not, each says how to install it
        assert specs[name].install_hint == 'pip install "arm-sqp[qp]"'


def test_settings_dataclass_is_what_the_backend_uses() -> None:
    default = OSQPBackend()
    assert default.config == OSQPSettings()
    assert default.settings["max_iter"] == OSQPSettings().max_iter == default.max_iter
    assert backend_spec("osqp").defaults()["max_iter"] == OSQPSettings().max_iter
    # keywords override the dataclass, fields of neither go to OSQP itself
    base = OSQPSettings(max_iter=50, refine=False)
    backend = make_backend("osqp", settings=base, max_iter=70, rho=0.3)
    assert backend.config == dataclasses.replace(base, max_iter=70)
    assert (backend.max_iter, backend.settings["rho"], backend.refine) == (70, 0.3, False)
    with pytest.raises(ValueError, match="stage_ipm"):
        make_backend("osqp", stage_ipm="yes")


def test_register_a_backend_of_ones_own(monkeypatch) -> None:
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._registered()))
    made = []

    def factory(**settings):
        made.append(settings)
        return OSQPBackend(**settings)

    spec = BackendSpec("mine", "OSQP under another name", factory, lambda: True, OSQPSettings)
    register_backend(spec)
    assert "mine" in available_backends()
    backend = make_backend("mine", max_iter=30)
    assert made == [{"max_iter": 30}] and backend.max_iter == 30
    with pytest.raises(ValueError, match="already registered"):
        register_backend(spec)
    register_backend(dataclasses.replace(spec, is_available=lambda: False), replace=True)
    assert "mine" not in available_backends()
    with pytest.raises(SolverError, match="'mine' is not installed; available here: osqp"):
        make_backend("mine")
    with pytest.raises(SolverError, match="unknown QP solver 'nope'"):
        make_backend("nope")
