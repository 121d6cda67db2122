"""The architecture, checked from the code itself so the README's picture cannot drift.

Every rule reads the sources with :mod:`ast` (imports at module level, inside functions and under
``TYPE_CHECKING`` alike) or imports the modules, and each test lists every offender as
``path:line: why`` so one run shows the whole of what is wrong:

- package faces: each ``__init__.py`` declares ``__all__``, sorted (ruff's RUF022 order), without
  duplicates, naming things that exist;
- the import graph between the project's modules has no circles, and the floors point down:
  ``pipeline`` -> ``perception`` -> ``motion`` -> ``ppc_data``; ``motion`` never imports Open3D,
  OpenCV, Zenoh or Rerun, ``perception`` never Zenoh or Rerun; every project import resolves;
- no private name (``_x``) is imported from, or reached into, another module, and no module
  touches another module's objects' private members;
- the ``packages`` list in pyproject.toml is exactly the folders with an ``__init__.py``;
- one version: the faces' ``__version__`` is the installed distribution's;
- every exception class derives from ``motion.errors.PPCError`` through its package's root and is
  defined in that package's ``errors`` module;
- no module over ``MAX_LINES`` lines; every module has a docstring;
- the method is cited from docs/method.md, by sections that exist; docs/architecture.md has a
  line for every module and none for a module that is gone.
"""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import inspect
import re
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# source folder -> the import name it installs as
PACKAGES = {"motion": "motion", "perception": "perception", "pipeline": "pipeline", "data": "ppc_data"}
# floor of each top-level package: a module may import only its own floor and those below it
FLOORS = {"ppc_data": 0, "motion": 1, "perception": 2, "pipeline": 3}
# third-party packages a floor must never import (by top-level import name)
FORBIDDEN_EXTERNAL = {
    "ppc_data": {"open3d", "cv2", "zenoh", "rerun"},
    "motion": {"open3d", "cv2", "zenoh", "rerun"},
    "perception": {"zenoh", "rerun"},
}
# the errors module and root class of each package
ERROR_ROOTS = {
    "motion": ("motion.errors", "MotionError"),
    "perception": ("perception.errors", "PerceptionError"),
    "pipeline": ("pipeline.errors", "PipelineError"),
}
MAX_LINES = 450


@dataclass(frozen=True)
class Module:
    name: str  # dotted import name, e.g. "motion.robot.model"
    path: Path
    is_package: bool  # an __init__.py

    @property
    def rel(self) -> str:
        return str(self.path.relative_to(ROOT))

    @property
    def package(self) -> str:
        """The package a relative import is resolved against."""
        return self.name if self.is_package else self.name.rpartition(".")[0]


@dataclass(frozen=True)
class Import:
    source: Module
    line: int
    target: str  # dotted module name as written (resolved if relative)
    names: tuple[str, ...]  # for ``from target import a, b``; empty for ``import target``


@cache
def modules() -> dict[str, Module]:
    found: dict[str, Module] = {}
    for folder, top in PACKAGES.items():
        base = ROOT / folder
        files = [base / "__init__.py"] if top == "ppc_data" else sorted(base.rglob("*.py"))
        for path in files:
            parts = list(path.relative_to(base).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts.pop()
            name = ".".join([top, *parts])
            found[name] = Module(name, path, is_package)
    return found


@cache
def tree(name: str) -> ast.Module:
    """The module's syntax tree; an empty one when it does not parse (reported by
    test_every_module_parses, so that one broken file does not hide every other rule)."""
    module = modules()[name]
    try:
        return ast.parse(module.path.read_text(), filename=str(module.path))
    except SyntaxError:
        return ast.Module(body=[], type_ignores=[])


def test_every_module_parses() -> None:
    broken = []
    for module in modules().values():
        try:
            ast.parse(module.path.read_text(), filename=str(module.path))
        except SyntaxError as exc:
            broken.append(f"{module.rel}:{exc.lineno}: {exc.msg}")
    assert not broken, "\n".join(broken)


def imports_of(module: Module) -> Iterator[Import]:
    """Every import statement of a module, wherever it stands (ast.walk sees function bodies and
    ``if TYPE_CHECKING:`` blocks too: a type-only dependency is still a dependency)."""
    for node in ast.walk(tree(module.name)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Import(module, node.lineno, alias.name, ())
        elif isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                base = module.package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([target] if target else []))
            yield Import(module, node.lineno, target, tuple(a.name for a in node.names))


def top_name(dotted: str) -> str:
    return dotted.partition(".")[0]


def project_edges() -> Iterator[tuple[Import, str]]:
    """(import, project module it loads): ``from a.b import c`` loads ``a.b.c`` when that is a
    module, else ``a.b``. A parent package run on the way (Python runs ``a/__init__`` before
    ``a.b``) is not counted as an edge, as in every import-graph tool."""
    mods = modules()
    for module in mods.values():
        for imp in imports_of(module):
            if top_name(imp.target) not in FLOORS:
                continue
            if imp.names:
                subs = [f"{imp.target}.{n}" for n in imp.names if f"{imp.target}.{n}" in mods]
                plain = [n for n in imp.names if f"{imp.target}.{n}" not in mods]
                yield from ((imp, s) for s in subs)
                if plain:
                    yield imp, imp.target
            else:
                yield imp, imp.target


def where(imp: Import) -> str:
    return f"{imp.source.rel}:{imp.line}"


# -- package faces ----------------------------------------------------------------------------------
def package_names() -> list[str]:
    return sorted(name for name, m in modules().items() if m.is_package)


def declared_all(name: str) -> tuple[int, list[str]] | None:
    """(line, names) of the module's ``__all__ = [...]`` literal, or None when it has none."""
    for node in tree(name).body:
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            return node.lineno, list(ast.literal_eval(value))
    return None


def face_order(name: str) -> tuple[int, str]:
    """The order ruff's RUF022 keeps (``ruff check --select RUF022 --fix`` restores it):
    SCREAMING_SNAKE_CASE constants, then CamelCase classes, then everything else."""
    group = 0 if name.isupper() and len(name) > 1 else 1 if name[:1].isupper() else 2
    return group, name


@pytest.mark.parametrize("name", package_names())
def test_package_face_declares_a_sorted_all_of_existing_names(name: str) -> None:
    rel = modules()[name].rel
    found = declared_all(name)
    assert found is not None, f"{rel}: no __all__ (a package face lists what it offers)"
    line, names = found
    duplicates = sorted({n for n in names if names.count(n) > 1})
    assert not duplicates, f"{rel}:{line}: __all__ names {duplicates} more than once"
    expected = sorted(names, key=face_order)
    assert names == expected, f"{rel}:{line}: __all__ is not sorted (ruff RUF022 order): expected {expected}"
    package = importlib.import_module(name)
    missing = [n for n in names if not hasattr(package, n)]
    assert not missing, f"{rel}:{line}: __all__ names {missing}, which {name} does not define"


# -- the import graph -------------------------------------------------------------------------------
def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module, or a module importing itself
    (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1 or node in graph.get(node, ()):
                    out.append(sorted(component))
    return out


def test_cycle_finder_finds_a_circle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert cycles({"a": {"a"}}) == [["a"]]


def test_no_import_circles() -> None:
    graph: dict[str, set[str]] = {name: set() for name in modules()}
    lines: dict[tuple[str, str], str] = {}
    for imp, target in project_edges():
        if target in graph and target != imp.source.name:
            graph[imp.source.name].add(target)
            lines.setdefault((imp.source.name, target), where(imp))
    found = cycles(graph)
    report = []
    for component in found:
        members = set(component)
        edges = sorted(
            f"{lines[(a, b)]}: {a} -> {b}" for a in component for b in graph[a] & members if (a, b) in lines
        )
        report.append(" <-> ".join(component) + "\n    " + "\n    ".join(edges))
    assert not found, "import circles:\n" + "\n".join(report)


def test_every_project_import_resolves() -> None:
    mods = modules()
    broken = []
    for imp, target in project_edges():
        if target not in mods:
            broken.append(f"{where(imp)}: imports {target}, which is not a module of the project")
    assert not broken, "\n".join(broken)


def test_floors_point_down() -> None:
    wrong = []
    for imp, target in project_edges():
        here, there = top_name(imp.source.name), top_name(target)
        if FLOORS[there] > FLOORS[here]:
            wrong.append(
                f"{where(imp)}: {here} (floor {FLOORS[here]}) imports {target} (floor {FLOORS[there]})"
            )
    assert not wrong, "imports pointing up:\n" + "\n".join(wrong)


def test_floors_keep_out_of_heavy_dependencies() -> None:
    wrong = []
    for module in modules().values():
        forbidden = FORBIDDEN_EXTERNAL.get(top_name(module.name), set())
        for imp in imports_of(module):
            if top_name(imp.target) in forbidden:
                wrong.append(f"{where(imp)}: {top_name(module.name)} imports {imp.target}")
    assert not wrong, "\n".join(wrong)


# -- private names ----------------------------------------------------------------------------------
def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_names_across_modules() -> None:
    """``from x import _y`` and ``x._y`` on an imported project module are both reaching in."""
    mods = modules()
    wrong = []
    for module in mods.values():
        module_aliases: dict[str, str] = {}
        for imp in imports_of(module):
            if top_name(imp.target) not in FLOORS:
                continue
            if imp.names:
                for n in imp.names:
                    if is_private(n):
                        wrong.append(f"{where(imp)}: from {imp.target} import {n}")
                    elif f"{imp.target}.{n}" in mods:
                        module_aliases[n] = f"{imp.target}.{n}"
            elif any(is_private(part) for part in imp.target.split(".")):
                wrong.append(f"{where(imp)}: import {imp.target}")
        for node in ast.walk(tree(module.name)):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.asname and top_name(alias.name) in FLOORS:
                        module_aliases[alias.asname] = alias.name
        for node in ast.walk(tree(module.name)):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in module_aliases
                and is_private(node.attr)
            ):
                wrong.append(f"{module.rel}:{node.lineno}: {module_aliases[node.value.id]}.{node.attr}")
    assert not wrong, "private names used across modules:\n" + "\n".join(sorted(set(wrong)))


def names_defined_in(module: Module) -> set[str]:
    """Attribute names a module itself gives meaning to: ``obj.x = ...`` targets, class-level
    fields, functions and methods, keyword arguments (``set_defaults(_run=...)``)."""
    names: set[str] = set()
    for node in ast.walk(tree(module.name)):
        if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        elif isinstance(node, ast.keyword) and node.arg:
            names.add(node.arg)
    return names


def test_no_private_attributes_reached_from_another_module() -> None:
    """``other._x`` (other than ``self``, ``cls`` or ``super()``) is allowed only for an ``_x`` the
    same module defines: a private member is the business of the module that owns it."""
    wrong: list[tuple[str, int, str]] = []
    for module in modules().values():
        own = names_defined_in(module)
        for node in ast.walk(tree(module.name)):
            if not (isinstance(node, ast.Attribute) and is_private(node.attr)) or node.attr in own:
                continue
            owner = node.value
            if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
                continue
            if isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name) and owner.func.id == "super":
                continue
            wrong.append((module.rel, node.lineno, f"{ast.unparse(owner)}.{node.attr}"))
    report = [f"{rel}:{line}: {what}" for rel, line, what in sorted(set(wrong))]
    assert not report, "private members of another module's objects:\n" + "\n".join(report)


# -- distribution -----------------------------------------------------------------------------------
def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_pyproject_lists_exactly_the_package_folders() -> None:
    setuptools = pyproject()["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    on_disk = set(package_names())
    assert listed == on_disk, (
        f"pyproject.toml [tool.setuptools] packages: missing {sorted(on_disk - listed)}, "
        f"not a package folder {sorted(listed - on_disk)}"
    )
    assert setuptools.get("package-dir", {}).get("ppc_data") == "data"


def test_one_version() -> None:
    installed = importlib.metadata.version("ppc-pipeline")
    assert pyproject()["project"]["version"] == installed, (
        "pyproject.toml version differs from the installed distribution's: re-install (make setup)"
    )
    for face in ("motion", "perception", "pipeline"):
        assert importlib.import_module(face).__version__ == installed, f"{face}.__version__"


# -- errors -----------------------------------------------------------------------------------------
def importable() -> list[str]:
    # __main__ modules run their program on import
    return sorted(n for n in modules() if not n.endswith(".__main__"))


def test_every_error_derives_from_its_package_root() -> None:
    from motion.errors import PPCError

    wrong = []
    for name in importable():
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            wrong.append(f"{modules()[name].rel}: cannot be imported: {exc}")
            continue
        top = top_name(name)
        for cls_name, cls in vars(module).items():
            if not (inspect.isclass(cls) and issubclass(cls, BaseException)) or cls.__module__ != name:
                continue
            line = inspect.getsourcelines(cls)[1]
            at = f"{modules()[name].rel}:{line}: {cls_name}"
            if cls is PPCError:
                continue
            if not issubclass(cls, PPCError):
                bases = ", ".join(b.__name__ for b in cls.__bases__)
                wrong.append(f"{at}({bases}) does not derive from motion.errors.PPCError")
                continue
            if top not in ERROR_ROOTS:
                wrong.append(f"{at}: {top} has no error root; errors live in the packages' errors modules")
                continue
            errors_module, root_name = ERROR_ROOTS[top]
            root = getattr(importlib.import_module(errors_module), root_name)
            if not issubclass(cls, root):
                wrong.append(f"{at} does not derive from {errors_module}.{root_name}")
            if name != errors_module:
                wrong.append(f"{at} is defined outside {errors_module}")
    assert not wrong, "\n".join(wrong)


# -- size -------------------------------------------------------------------------------------------
def test_no_module_over_the_line_limit() -> None:
    over = []
    for module in modules().values():
        n = len(module.path.read_text().splitlines())
        if n > MAX_LINES:
            over.append(f"{module.rel}: {n} lines")
    assert not over, f"modules over {MAX_LINES} lines (split by concern):\n" + "\n".join(sorted(over))


def test_every_module_has_a_docstring() -> None:
    missing = [
        m.rel for m in modules().values() if tree(m.name).body and ast.get_docstring(tree(m.name)) is None
    ]
    assert not missing, "modules without a docstring:\n" + "\n".join(sorted(missing))


# -- the method's document --------------------------------------------------------------------------
def cited_files() -> list[Path]:
    files = [m.path for m in modules().values()]
    files += sorted((ROOT / "tests").rglob("*.py")) + sorted((ROOT / "examples").glob("*.py"))
    files += [
        ROOT / "README.md",
        *sorted((ROOT / "docs").glob("*.md")),
        *sorted((ROOT / "data").rglob("*.urdf")),
    ]
    return [f for f in files if f.name != "method.md" and f != Path(__file__).resolve()]


def test_the_method_is_cited_from_the_repository() -> None:
    """The method lives in docs/method.md (METHOD.md was outside the project), and every section
    a citation names exists there."""
    text = (ROOT / "docs" / "method.md").read_text()
    sections = {int(n) for n in re.findall(r"^## (\d+)\. ", text, re.M)}
    wrong = []
    for path in cited_files():
        for line_no, line in enumerate(path.read_text().splitlines(), 1):
            at = f"{path.relative_to(ROOT)}:{line_no}"
            if "METHOD.md" in line:
                wrong.append(f"{at}: cites METHOD.md (use docs/method.md)")
            for cite in re.finditer(r"method\.md,? sections? (\d+)(?:\s*(?:-|to|and)\s*(\d+))?", line):
                for n in filter(None, cite.groups()):
                    if int(n) not in sections:
                        wrong.append(f"{at}: docs/method.md has no section {n}")
    assert not wrong, "\n".join(wrong)


# -- the picture ------------------------------------------------------------------------------------
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def test_the_architecture_picture_names_every_module_and_only_those() -> None:
    """The picture a newcomer reads is kept true: each module has its line, and no line names a
    module that is gone."""
    text = ARCHITECTURE.read_text()
    named = set(re.findall(r"`((?:motion|perception|pipeline|data)/[\w/]*\.py)`", text))
    on_disk = {m.rel for m in modules().values()}
    assert not on_disk - named, f"{ARCHITECTURE.name} does not describe: {sorted(on_disk - named)}"
    assert not named - on_disk, (
        f"{ARCHITECTURE.name} names modules that do not exist: {sorted(named - on_disk)}"
    )
