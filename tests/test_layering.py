"""Dependencies flow one way: recorder ← trainer ← app; inside app, core ← ui ← cli."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "recorder": {"trainer", "app"},
    "trainer": {"app"},
}


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_layers_do_not_import_higher_ones(package: str):
    offenders = {
        str(path.relative_to(ROOT)): sorted(imported_roots(path) & FORBIDDEN[package])
        for path in (ROOT / package).rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def _app_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    modules = {
        n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and n.level == 0
    }
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    return {m for m in modules if m == "app" or m.startswith("app.")}


APP_BOUNDARIES = {
    "core": ("app.ui", "app.cli"),
    "ui": ("app.cli",),
    "sim": ("app.ui", "app.cli"),
    "devices": ("app.ui", "app.cli"),
    "evaluation": ("app.ui", "app.cli"),
    "review": ("app.ui", "app.cli"),
    "experiments": ("app.ui", "app.cli"),
    "interop": ("app.ui", "app.cli"),
}
"""Inside ``app``: the real-time core imports neither the UI nor the command line; only the command line
starts the UI; nothing but the command line imports the command line."""


@pytest.mark.parametrize("package", sorted(APP_BOUNDARIES))
def test_app_packages_keep_their_boundaries(package: str):
    forbidden = APP_BOUNDARIES[package]
    offenders = {
        str(path.relative_to(ROOT)): sorted(m for m in _app_imports(path) if m.startswith(forbidden))
        for path in (ROOT / "app" / package).rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_modules_at_the_top_of_app_import_neither_the_ui_nor_the_command_line():
    for path in (ROOT / "app").glob("*.py"):
        assert not any(m.startswith(("app.ui", "app.cli")) for m in _app_imports(path)), path


@pytest.mark.parametrize("argv", [["--help"], ["info", "--help"], ["info", "missing.mcap"]])
def test_quick_commands_do_not_import_heavy_libraries(argv: list[str], tmp_path: Path):
    probe = (
        "import sys\n"
        "from app.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in ('torch', 'sklearn', 'viser', 'matplotlib') if m in sys.modules)\n"
        "print('HEAVY=' + ','.join(heavy))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=tmp_path, timeout=60, check=False
    )
    assert "HEAVY=\n" in out.stdout, out.stdout + out.stderr
