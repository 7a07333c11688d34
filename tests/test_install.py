"""The tests exercise the installed package, and the installed package is complete.

The package sits at the top level of the repository (``arm_sqp/``), so ``python -m pytest``
run from the repository root could import the working tree through ``sys.path[0]`` even when
the package is not installed, or when another copy is.  These tests start fresh interpreters
in an unrelated folder (``cwd=tmp_path``) and check that they find the very package this test
session imports, that its packaged URDF is there, and that the ``arm-sqp`` entry point runs.
The last test builds an sdist and a wheel from it and looks inside both.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import arm_sqp
from arm_sqp import PACKAGED_URDF, Arm

REPO = Path(__file__).resolve().parents[1]
PROBE = (
    "import json, arm_sqp; arm = arm_sqp.Arm.from_urdf(); "
    "print(json.dumps({'file': arm_sqp.__file__, 'urdf': str(arm_sqp.PACKAGED_URDF), "
    "'B': arm.mass_matrix([0.3, 0.7]).tolist()}))"
)


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120)


def test_interpreter_elsewhere_imports_the_tested_package(tmp_path):
    proc = _run([sys.executable, "-c", PROBE], tmp_path)
    assert proc.returncode == 0, (
        "arm_sqp cannot be imported outside the repository: install it "
        f"(pip install -e .) -- {proc.stderr.strip()[-300:]}"
    )
    found = json.loads(proc.stdout)
    # a session that imported the working tree by accident would see another file here
    assert Path(found["file"]).resolve() == Path(arm_sqp.__file__).resolve()
    assert Path(found["urdf"]).resolve() == PACKAGED_URDF.resolve()
    assert Path(found["urdf"]).is_file()
    np.testing.assert_allclose(found["B"], Arm.from_urdf().mass_matrix([0.3, 0.7]), rtol=1e-14)
    assert str(tmp_path) not in found["file"]


def test_entry_point_runs_from_elsewhere(tmp_path):
    # an editable install leaves arm_sqp.egg-info in the repository: the same entry seen twice
    eps = {e.value for e in metadata.entry_points(group="console_scripts") if e.name == "arm-sqp"}
    assert eps == {"arm_sqp.cli:main"}
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    script = shutil.which("arm-sqp", path=search)
    assert script, "the arm-sqp entry point is not on PATH: install the package"
    proc = _run([script, "model", "--q", "0.3,0.7", "--v", "0.1,0.2", "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(out["urdf"]).resolve() == PACKAGED_URDF.resolve()
    arm = Arm.from_urdf()
    np.testing.assert_allclose(out["B"], arm.mass_matrix([0.3, 0.7]), rtol=1e-14)
    np.testing.assert_allclose(out["G"], arm.gravity([0.3, 0.7]), rtol=1e-14)


def _copy_source(dst: Path) -> Path:
    ignore = shutil.ignore_patterns(
        ".git",
        "*venv*",
        "build",
        "dist",
        "*.egg-info",
        "__pycache__",
        "arm_sqp_out",
        ".*_cache",
        ".hypothesis",
    )
    return Path(shutil.copytree(REPO, dst / "src", symlinks=True, ignore=ignore))


@pytest.mark.slow
def test_wheel_built_from_the_sdist_carries_every_package_file_and_entry_point(tmp_path):
    pytest.importorskip("build", reason="needs the 'build' package (the test extra has it)")
    src = _copy_source(tmp_path)  # build writes egg-info into the source folder: not ours
    proc = _run([sys.executable, "-m", "build", "--outdir", str(tmp_path / "dist"), str(src)],
                tmp_path)  # fmt: skip  # sdist first, then the wheel from the unpacked sdist
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (sdist,) = (tmp_path / "dist").glob("*.tar.gz")
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    with tarfile.open(sdist) as tar:
        members = {m.name.split("/", 1)[1]: m for m in tar.getmembers() if "/" in m.name}
        top = members["urdf/two_link.urdf"]
        assert top.isfile(), "the sdist must store urdf/two_link.urdf as a file, not a link"
        assert tar.extractfile(top).read() == PACKAGED_URDF.read_bytes()
        needed_files = ("arm_sqp/data/two_link.urdf", "tests/conftest.py", "tests/fd.py")
        for needed in (*needed_files, "docs/index.md", "docs/conf.py"):
            assert needed in members, needed
        assert any(name.startswith("examples/") for name in members)
    package_files = {
        f.relative_to(src).as_posix()
        for f in (src / "arm_sqp").rglob("*")
        if f.is_file() and "__pycache__" not in f.parts
    }  # every module and data file (URDF, C sources of the compiled kernels)
    assert package_files - set(members) == set(), "missing from the sdist"
    with zipfile.ZipFile(wheel) as whl:
        names = whl.namelist()
        assert package_files - set(names) == set(), "missing from the wheel"
        assert whl.read("arm_sqp/data/two_link.urdf") == PACKAGED_URDF.read_bytes()
        (entry,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
        assert "arm-sqp = arm_sqp.cli:main" in whl.read(entry).decode()
        assert not any(n.startswith(("tests/", "examples/", "urdf/")) for n in names)
