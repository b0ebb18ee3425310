"""Packaging: the MJCF assets ship inside the wheel and are found at run time, installed or not."""

from __future__ import annotations

import subprocess
import sys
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


def test_wheel_contains_assets_and_type_marker(wheel: Path):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {p.name for p in (ROOT / "assets").glob("*.xml")}
    assert expected, "no MJCF in assets/"
    for name in expected:
        assert f"quadsmc_gym/assets/{name}" in names
    assert "quadsmc_gym/py.typed" in names


def test_installed_wheel_loads_scene_outside_checkout(wheel: Path, tmp_path: Path):
    # A plain `pip install .` into a fresh environment (dependencies from this interpreter),
    # imported from a directory that is not the checkout.
    env_dir = tmp_path / "venv"
    venv.create(env_dir, system_site_packages=True, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True)
    code = (
        "import quadsmc_gym, mujoco; from quadsmc_gym.assets import asset_dir, asset_path;"
        "import pathlib; d = asset_dir(); print(quadsmc_gym.__file__); print(d);"
        "m = mujoco.MjModel.from_xml_path(str(asset_path('s500.xml'))); print(m.nbody)"
    )
    out = subprocess.run([str(py), "-I", "-c", code], check=True, capture_output=True, text=True,
                         cwd=tmp_path).stdout.split("\n")
    pkg_file, found_dir, nbody = out[0], out[1], int(out[2])
    assert str(env_dir) in pkg_file, pkg_file
    assert found_dir.startswith(str(env_dir)) and found_dir.endswith("quadsmc_gym/assets")
    assert nbody > 1
