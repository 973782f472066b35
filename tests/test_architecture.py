"""Architecture: the import-layer contracts of ``.importlinter`` hold, and no module imports a private name of
another r1_wbc module.

The contracts are checked by import-linter (``lint-imports``, from the venv of this interpreter), one test per
contract, so a failure names the contract and shows import-linter's own report of the offending import chains.
A contract known to be broken today is expected to fail (``EXPECTED_BROKEN``, strict): when someone makes it
true, its test turns into a failure that asks for the mark to be removed. The private-name check is an ``ast``
scan of every ``.py`` under ``r1_wbc/``, ``tests/`` and ``bench/``, which import-linter cannot do.
"""

from __future__ import annotations

import ast
import configparser
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / ".importlinter"
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
PACKAGE = "r1_wbc"
SCANNED = ("r1_wbc", "tests", "bench")

# Contracts that are broken today, by contract id, with the reason; their tests are strict xfails.
EXPECTED_BROKEN: dict[str, str] = {}


def contract_ids() -> list[str]:
    parser = configparser.ConfigParser()
    if not parser.read(CONFIG):
        raise FileNotFoundError(f"{CONFIG} not found")
    prefix = "importlinter:contract:"
    return [section[len(prefix):] for section in parser.sections() if section.startswith(prefix)]


def _contract_params() -> list:
    """Every contract of the file; the expected-broken ones as strict xfails that only a broken contract
    satisfies (an error running lint-imports is not one)."""
    return [pytest.param(c, marks=pytest.mark.xfail(strict=True, raises=pytest.fail.Exception,
                                                    reason=EXPECTED_BROKEN[c]))
            if c in EXPECTED_BROKEN else c for c in contract_ids()]


# --- import-linter ----------------------------------------------------------------------------------------

def test_the_expected_broken_contracts_exist():
    missing = sorted(set(EXPECTED_BROKEN) - set(contract_ids()))
    assert not missing, f"EXPECTED_BROKEN names contracts that {CONFIG.name} does not have: {missing}"


@pytest.mark.parametrize("contract", _contract_params())
def test_import_contract_is_kept(contract):
    if not LINT_IMPORTS.is_file():
        raise RuntimeError(f"{LINT_IMPORTS} not found: install import-linter into this venv "
                           f"({sys.executable} -m pip install import-linter)")
    result = subprocess.run([str(LINT_IMPORTS), str(CONFIG), "--contract", contract, "--no-cache", "--no-logo"],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    report = result.stdout + result.stderr
    if result.returncode != 0 and "BROKEN" not in report:  # not a verdict: a config or installation error
        raise RuntimeError(f"lint-imports could not check contract {contract} (exit {result.returncode}):\n{report}")
    if result.returncode != 0:
        pytest.fail(f"import contract {contract!r} of {CONFIG.name} is broken:\n{report}", pytrace=False)


# --- private names ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PrivateUse:
    path: str
    line: int
    text: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.text}"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules(root: Path = REPO) -> set[str]:
    """Dotted names of every module and package of r1_wbc."""
    return {_module_name(p, root) for p in (root / PACKAGE).rglob("*.py")}


def _dotted(node: ast.expr) -> list[str] | None:
    """``a.b.c`` as ``[a, b, c]``; None for anything but a chain of attributes on a name."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    parts.append(node.id)
    return parts[::-1]


def private_uses(source: str, module: str, is_package: bool, modules: set[str], path: str = "<source>"
                 ) -> list[PrivateUse]:
    """Private names of other r1_wbc modules that ``source`` (module ``module``) imports: ``from r1_wbc.x import
    _y`` (relative imports resolved) and ``r1_wbc.x._y`` through ``import r1_wbc.x [as m]`` or ``from r1_wbc
    import x``. Dunder names and ``from __future__`` are allowed."""
    tree = ast.parse(source, filename=path)
    uses: list[PrivateUse] = []
    bound: dict[str, str] = {}  # local name → the r1_wbc module it is bound to
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == PACKAGE or alias.name.startswith(PACKAGE + "."):
                    if alias.asname:
                        bound[alias.asname] = alias.name
                    else:
                        bound[PACKAGE] = PACKAGE
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source_module = ".".join(base + ([node.module] if node.module else []))
            else:
                source_module = node.module or ""
            if source_module == "__future__" or not (source_module == PACKAGE
                                                     or source_module.startswith(PACKAGE + ".")):
                continue
            for alias in node.names:
                if _private(alias.name) and source_module != module:
                    uses.append(PrivateUse(path, node.lineno, f"from {source_module} import {alias.name}"))
                elif f"{source_module}.{alias.name}" in modules:
                    bound[alias.asname or alias.name] = f"{source_module}.{alias.name}"
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not isinstance(node.ctx, ast.Load):
            continue
        parts = _dotted(node)
        if parts is None or parts[0] not in bound or not _private(parts[-1]):
            continue
        owner = ".".join([bound[parts[0]], *parts[1:-1]])
        if owner in modules and owner != module:
            uses.append(PrivateUse(path, node.lineno, f"{'.'.join(parts)} (private name of {owner})"))
    return uses


def test_no_module_imports_a_private_name_of_another():
    modules = package_modules()
    found: list[PrivateUse] = []
    for top in SCANNED:
        for path in sorted((REPO / top).rglob("*.py")):
            found += private_uses(path.read_text(), _module_name(path, REPO), path.name == "__init__.py", modules,
                                  str(path.relative_to(REPO)))
    if found:
        pytest.fail("private names (a leading underscore) of r1_wbc modules used from another module; make them "
                    "public or move the code:\n" + "\n".join(map(str, sorted(found, key=str))), pytrace=False)


def test_the_private_name_scan_sees_every_form():
    """The scan itself: each form of private import is found, public and dunder names and own names are not."""
    modules = {"r1_wbc", "r1_wbc.robot", "r1_wbc.robot.model", "r1_wbc.tasks", "r1_wbc.tasks.runner"}
    source = "\n".join([
        "from __future__ import annotations",
        "import r1_wbc.robot.model",
        "import r1_wbc.robot.model as m",
        "from r1_wbc.robot import model",
        "from r1_wbc.robot.model import _hidden, ARMS, __doc__",
        "from . import _sibling",
        "from .runner import _wrap",
        "a = r1_wbc.robot.model._hidden2",
        "b = m._hidden3",
        "c = model._hidden4",
        "d = model.RobotModel._method",  # a class's private attribute: not an imported name
        "e = m.__file__",
        "f = _wrap(0.0)",
    ])
    uses = private_uses(source, "r1_wbc.tasks.report", False, modules)
    assert [(u.line, u.text.split(" (")[0]) for u in sorted(uses, key=lambda u: u.line)] == [
        (5, "from r1_wbc.robot.model import _hidden"),
        (6, "from r1_wbc.tasks import _sibling"),
        (7, "from r1_wbc.tasks.runner import _wrap"),
        (8, "r1_wbc.robot.model._hidden2"),
        (9, "m._hidden3"),
        (10, "model._hidden4"),
    ]
    assert private_uses("from r1_wbc.tasks.runner import _wrap\n", "r1_wbc.tasks.runner", False, modules) == []
