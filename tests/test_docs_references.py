"""How the docs build resolves references (docs/_ext/arm_sqp_docs.py), in a small Sphinx
project with the docs' own configuration: an object resolves by any path it can be imported by
to its one entry, an object without an entry of its own to the documented object that holds it,
and a reference to something that does not exist, or to another library's object reached
through an arm_sqp module, stays a warning (which fails the strict build)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("numpydoc")
pytest.importorskip("myst_parser")
pytest.importorskip("furo")

pytestmark = pytest.mark.slow

DOCS = Path(__file__).resolve().parents[1] / "docs"

GOOD = {  # title: (reference, the page and anchor it must lead to)
    "a1": ("class", "arm_sqp.Arm", "model.html#arm_sqp.model.Arm"),
    "a2": ("class", "arm_sqp.model.arm.Arm", "model.html#arm_sqp.model.Arm"),
    "a3": ("meth", "arm_sqp.Arm.mass_matrix", "model.html#arm_sqp.model.Arm.mass_matrix"),
    "a4": ("attr", "arm_sqp.Arm.ee_frame", "model.html#arm_sqp.model.Arm"),  # instance attribute
    "a5": ("func", "arm_sqp.model.robots.robot_urdf", "model.html#module-arm_sqp.model.robots"),
    "a6": ("exc", "arm_sqp.model.urdf_load.InputError", "errors.html#arm_sqp.errors.InputError"),
    # relative to the current module (arm_sqp.model.urdf_load): its own and imported names
    "r1": ("func", "prepare_urdf", "model.html#module-arm_sqp.model.urdf_load"),
    "r2": ("exc", "ModelError", "errors.html#arm_sqp.errors.ModelError"),
}
BAD = {
    "b1": ("func", "arm_sqp.model.no_such_function"),
    "b2": ("meth", "arm_sqp.Arm.no_such_method"),
    "b3": ("class", "arm_sqp.model.arm.np"),  # numpy, imported by the module
    "b4": ("mod", "arm_sqp.objective"),
}


def role(title: str, kind: str, target: str) -> str:
    return f":{kind}:`{title} <{target}>`"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[str, str]:
    src = tmp_path_factory.mktemp("src")
    out = src.parent / "out"
    (src / "conf.py").write_text(
        f"__file__ = {str(DOCS / 'conf.py')!r}\n"
        f"exec(compile(open(__file__).read(), __file__, 'exec'))\n"
        "arm_sqp_api_pages = ['arm_sqp.model', 'arm_sqp.errors']\n"
    )
    (src / "index.rst").write_text("Index\n=====\n\n.. toctree::\n\n   model\n   errors\n   refs\n")
    (src / "model.rst").write_text("Model\n=====\n\n.. api-package:: arm_sqp.model\n")
    (src / "errors.rst").write_text("Errors\n======\n\n.. api-package:: arm_sqp.errors\n")
    absolute = [role(t, k, r) for t, (k, r, _) in GOOD.items() if not t.startswith("r")]
    relative = [role(t, k, r) for t, (k, r, _) in GOOD.items() if t.startswith("r")]
    bad = [role(t, k, r) for t, (k, r) in BAD.items()]
    (src / "refs.rst").write_text(
        "Refs\n====\n\n"
        + "".join(f"{line}\n\n" for line in absolute + bad)
        + ".. py:currentmodule:: arm_sqp.model.urdf_load\n\n"
        + "".join(f"{line}\n\n" for line in relative)
    )
    warnings = src.parent / "warnings.txt"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-q", "-n", "-b", "html", "-w", str(warnings)]
        + [str(src), str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return (out / "refs.html").read_text(), warnings.read_text()


def href_of(html: str, title: str) -> str | None:
    match = re.search(
        rf'<a class="reference internal" href="([^"]+)"[^>]*>(?:<[^>]+>)*{title}<', html
    )
    return match and match.group(1)


@pytest.mark.parametrize("title", GOOD)
def test_reference_leads_to_its_entry(built, title):
    html, _ = built
    assert href_of(html, title) == GOOD[title][2]


@pytest.mark.parametrize("title", BAD)
def test_reference_to_nothing_warns(built, title):
    html, warnings = built
    kind, target = BAD[title]
    assert href_of(html, title) is None
    assert f"py:{kind} reference target not found: {target}" in warnings


def test_only_the_bad_references_of_the_page_warn(built):
    _, warnings = built  # (the model page's docstrings name pages this project does not build)
    lines = [line for line in warnings.splitlines() if "refs.rst" in line]
    assert len(lines) == len(BAD), lines
