"""Dependencies point one way: sim <- learning, estimation <- testbed; nothing imports testbed."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {"sim": {"sim"}, "learning": {"learning", "sim"}, "estimation": {"estimation", "sim"},
           "testbed": {"testbed", "sim", "learning", "estimation"}}


def imported_packages(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out & (set(ALLOWED) | {"models"})


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_dependencies_point_one_way(package):
    for path in (ROOT / package).rglob("*.py"):
        bad = imported_packages(path) - ALLOWED[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_every_model_file_is_installed_with_the_package():
    """A non-editable install copies only what [tool.setuptools.package-data] names: a world or a
    maze left out works from the source tree and fails for every user of a wheel."""
    import fnmatch
    import tomllib
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = {pkg: ROOT / d for pkg, d in cfg["package-dir"].items()}
    data = cfg["package-data"]
    for path in (ROOT / "models").rglob("*"):
        if path.is_dir() or path.suffix in (".py", ".pyc") or "__pycache__" in path.parts:
            continue
        owner = max((p for p, d in dirs.items() if d in path.parents), key=lambda p: len(p))
        rel = path.relative_to(dirs[owner]).as_posix()
        assert any(fnmatch.fnmatch(rel, pat) for pat in data.get(owner, [])), \
            f"{path.relative_to(ROOT)} is not in package-data of {owner}"


def test_every_package_folder_is_installed():
    """A non-editable install copies only the packages [tool.setuptools] lists: a folder with an
    ``__init__.py`` left out (a module made a package) imports from the source tree and fails for
    every user of a wheel."""
    import tomllib
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = cfg.get("package-dir", {})
    listed = {ROOT / dirs.get(pkg, pkg.replace(".", "/")) for pkg in cfg["packages"]}
    for init in sorted(p for top in (*ALLOWED, "models") for p in (ROOT / top).rglob("__init__.py")):
        assert init.parent in listed, f"{init.parent.relative_to(ROOT)} is not in [tool.setuptools] packages"
