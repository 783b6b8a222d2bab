"""The code base stays ruff-clean (the configuration is in pyproject.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff") or str(Path(sys.executable).parent / "ruff")
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed (it comes with the test extra: pip install -e '.[test]')")
    result = subprocess.run([ruff, "check", "--no-cache", str(ROOT)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_import_layers_hold():
    """The import-linter contracts in pyproject.toml (the layers of DESIGN.md) are all kept."""
    lint = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    if not Path(lint).exists():
        pytest.skip("import-linter is not installed (it comes with the test extra: pip install -e '.[test]')")
    result = subprocess.run([lint, "--no-cache"], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr
    assert "0 broken" in result.stdout


def test_no_module_imports_user_error_from_a_cli_module():
    offenders = [str(p.relative_to(ROOT)) for p in ROOT.glob("[eap]*/**/*.py")
                 if "import UserError" in p.read_text(encoding="utf-8")
                 and "from experiment.errors import UserError" not in p.read_text(encoding="utf-8")]
    assert offenders == []
