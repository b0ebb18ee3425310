"""The documentation site: ``mkdocs build --strict`` passes, and every how-to's code runs.

The build needs the ``docs`` extra (mkdocs, mkdocs-material, mkdocstrings[python]); without it
the build test is skipped, saying so. The how-to examples need only the package: each Python
block of ``docs/howto/*.md`` is run as its own script in a fresh process (analytic plant, a few
seconds each once the kernels are compiled).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOWTO = ROOT / "docs" / "howto"
HOWTO_PAGES = ("add-scenario", "add-trajectory", "add-controller", "add-optimiser")
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _python_blocks(page: Path) -> list[str]:
    return _BLOCK.findall(page.read_text())


def _missing_docs_tools() -> list[str]:
    """The distributions of the ``docs`` extra that cannot be imported here."""
    modules = {"mkdocs": "mkdocs", "mkdocstrings": "mkdocstrings",
               "mkdocstrings_handlers": "mkdocstrings-python", "material": "mkdocs-material"}
    return [dist for mod, dist in modules.items() if importlib.util.find_spec(mod) is None]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["NO_MKDOCS_2_WARNING"] = "1"
    return env


@pytest.mark.slow
def test_docs_build_strict(tmp_path: Path) -> None:
    missing = _missing_docs_tools()
    if missing:
        pytest.skip(f"docs tools not installed ({', '.join(missing)}): "
                    "python -m pip install -e '.[docs]'")
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(site)],
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    assert "WARNING" not in proc.stderr, proc.stderr
    # the pages exist and the API pages were filled from the docstrings
    envs_page = (site / "environments" / "index.html").read_text()
    assert "S500FlightEnv" in envs_page and "Observation space" in envs_page
    api = (site / "reference" / "control" / "index.html").read_text()
    assert "SMCController" in api and "PolicyController" in api
    for page in HOWTO_PAGES:
        assert (site / "howto" / page / "index.html").is_file(), page
    assert (site / "paper" / "REPORT" / "index.html").is_file()
    # the Sphinx roles of the docstrings were turned into code, not shown raw
    assert ":class:`" not in api and ":func:`" not in api


@pytest.mark.slow
@pytest.mark.parametrize("page", HOWTO_PAGES)
def test_howto_examples_run(page: str, tmp_path: Path) -> None:
    blocks = _python_blocks(HOWTO / f"{page}.md")
    assert blocks, f"docs/howto/{page}.md has no python example"
    for i, code in enumerate(blocks):
        script = tmp_path / f"{page}_{i}.py"
        script.write_text(code)
        proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(),
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, (f"docs/howto/{page}.md, python block {i + 1} failed:\n"
                                      f"{proc.stdout}\n{proc.stderr}")


def test_sphinx_roles_become_code() -> None:
    spec = importlib.util.find_spec("griffe")
    if spec is None:
        pytest.skip("griffe (from mkdocstrings[python]) not installed")
    path = ROOT / "docs" / "_ext" / "sphinx_roles.py"
    mod_spec = importlib.util.spec_from_file_location("_sphinx_roles", path)
    assert mod_spec is not None and mod_spec.loader is not None
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
    text = ("see :class:`~quadsmc_gym.envs.flight.S500FlightEnv`, :func:`fly` and "
            ":meth:`FlightLog.metrics`; ``x`` stays")
    assert mod.convert_roles(text) == ("see `S500FlightEnv`, `fly` and `FlightLog.metrics`; "
                                       "``x`` stays")


def _first_bash_block(text: str) -> str:
    m = re.search(r"```bash\n(.*?)```", text, flags=re.S)
    assert m, "no bash block"
    return m.group(1)


def test_getting_started_shows_the_readmes_three_commands() -> None:
    """The README's three commands are the one source; the docs page repeats them verbatim
    (its second bash block), and its install line is the README's."""
    readme = _first_bash_block((ROOT / "README.md").read_text())
    page = (ROOT / "docs" / "getting-started.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", page, flags=re.S)
    assert readme in blocks, "docs/getting-started.md no longer shows the README's commands"
    install = readme.splitlines()[0].split("  #")[0].strip()
    assert blocks[0].strip() == install


def test_readme_opens_with_the_committed_reports_answer() -> None:
    # one story: the README's answer is the committed report's opening paragraph and its answer
    # table, word for word (both computed from the same flights: docs/paper/tables/claims.json)
    report = (ROOT / "docs" / "paper" / "REPORT.md").read_text().split("\n\n")
    at = next(i for i, p in enumerate(report) if p.startswith("**Does SMC + DOB beat a PID"))
    lead, table = report[at], report[at + 1]
    assert table.startswith("| protocol |") and "| the paper (real flights) |" in table
    readme = (ROOT / "README.md").read_text()
    assert lead in readme and table in readme
