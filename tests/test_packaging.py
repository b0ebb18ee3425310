"""Packaging: the MJCF assets ship inside the wheel and are found at run time, installed or not."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

import quadsmc_gym
from quadsmc_gym.assets import asset_dir, asset_path

ROOT = Path(__file__).resolve().parents[1]


def test_source_checkout_finds_top_level_assets():
    # Editable install / source checkout: the package sits beside the repository's assets/.
    if Path(quadsmc_gym.__file__).resolve().parent.parent != ROOT:
        pytest.skip("quadsmc_gym is not imported from this checkout")
    assert asset_dir() == ROOT / "assets"
    assert asset_path("s500.xml").is_file()


def test_unknown_asset_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match=r"no asset 'nope\.xml'"):
        asset_path("nope.xml")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)],
        check=True,
    )
    (whl,) = out.glob("quadsmc_gym-*.whl")
    return whl


@pytest.mark.slow
@pytest.mark.packaging
def test_wheel_contains_assets_and_type_marker(wheel: Path):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {p.name for p in (ROOT / "assets").glob("*.xml")}
    assert expected, "no MJCF in assets/"
    for name in expected:
        assert f"quadsmc_gym/assets/{name}" in names
    assert "quadsmc_gym/py.typed" in names


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    """Run ``cmd``; on a failure, fail with its output (pytest would hide the child's stderr)."""
    out = subprocess.run(cmd, capture_output=True, text=True, **kw)
    assert out.returncode == 0, (f"{' '.join(map(str, cmd))} exited {out.returncode}\n"
                                 f"stdout:\n{out.stdout[-3000:]}\nstderr:\n{out.stderr[-3000:]}")
    return out


@pytest.mark.slow
@pytest.mark.packaging
def test_installed_wheel_loads_scene_outside_checkout(wheel: Path, tmp_path: Path):
    # A plain `pip install .` into a fresh environment, imported from a directory that is not
    # the checkout. The dependencies come from the environment running the tests (a venv or
    # not): its site-packages are listed in a .pth of the new venv, after the venv's own (so the
    # wheel is imported, and the running environment's editable install is not processed).
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    child_site = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
                      ).stdout.strip()
    here = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(child_site) / "_tests_parent_env.pth").write_text("\n".join(here) + "\n")
    _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)])
    code = (
        "import quadsmc_gym, mujoco; from quadsmc_gym.assets import asset_dir, asset_path;"
        "import pathlib; d = asset_dir(); print(quadsmc_gym.__file__); print(d);"
        "m = mujoco.MjModel.from_xml_path(str(asset_path('s500.xml'))); print(m.nbody)"
    )
    out = _run([str(py), "-I", "-c", code], cwd=tmp_path).stdout.split("\n")
    pkg_file, found_dir, nbody = out[0], out[1], int(out[2])
    assert str(env_dir) in pkg_file, pkg_file
    assert found_dir.startswith(str(env_dir)) and found_dir.endswith("quadsmc_gym/assets")
    assert nbody > 1
