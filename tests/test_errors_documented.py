"""Every bare ``ValueError`` in ``gaitfit/`` is re-wrapped or documented (issue 19 item 6).

A user's file, option or data that is wrong raises a class of ``gaitfit/errors.py`` (the command
line prints it as one line with its exit code); a bare ``ValueError`` would be a traceback. So a
``raise ValueError(...)`` in library code is allowed only

(a) inside the body of a ``try`` of the same function whose handlers catch ``ValueError`` (it is
    re-wrapped there), or
(b) as a documented programming error: the function's numpydoc ``Raises`` section names
    ``ValueError``. For ``__init__`` / ``__post_init__`` and the class's private methods, and for
    a module's private helpers called only from inside one class, the class's docstring counts;
    for a nested function, an enclosing function's docstring counts.

The files that had undocumented sites when this check came are listed with their count: a count
only goes down (the test asks for it to be lowered as sites are fixed, and the entry removed at 0),
never up, and no new file may join.
"""

from __future__ import annotations

import ast
import re

from conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "gaitfit"

#: Undocumented ``raise ValueError`` sites per file that are tolerated: none since issue 19 (keep it so).
UNDOCUMENTED: dict[str, int] = {}

#: What a ``except`` clause must name to count as catching a ValueError.
_CATCHES_VALUE_ERROR = {"ValueError", "Exception", "BaseException"}
_CLASS_METHODS = {"__init__", "__post_init__", "__new__"}
_FUNCTIONS = (ast.FunctionDef, ast.AsyncFunctionDef)
_SECTION = re.compile(r"^\s*(\w[\w ]*)\n\s*-{3,}\s*$", re.MULTILINE)


def documents_value_error(docstring: str | None) -> bool:
    """Whether a numpydoc docstring's ``Raises`` section names ``ValueError``."""
    if not docstring:
        return False
    headers = list(_SECTION.finditer(docstring))
    for i, header in enumerate(headers):
        if header.group(1).strip() != "Raises":
            continue
        end = headers[i + 1].start() if i + 1 < len(headers) else len(docstring)
        body = docstring[header.end() : end]
        if re.search(r"^\s*ValueError\b", body, re.MULTILINE):
            return True
    return False


def _raises_value_error(node: ast.Raise) -> bool:
    exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
    return isinstance(exc, ast.Name) and exc.id == "ValueError"


def _catches_value_error(handler: ast.ExceptHandler) -> bool:
    if handler.type is None:
        return True
    names = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(n, ast.Name) and n.id in _CATCHES_VALUE_ERROR for n in names)


class _Sites(ast.NodeVisitor):
    """The ``raise ValueError`` sites of one module with their scopes (enclosing classes and functions)."""

    def __init__(self) -> None:
        self.scopes: list[ast.AST] = []
        self.caught = 0  # depth of the try bodies (of the current function) that catch ValueError
        self.found: list[tuple[ast.Raise, tuple[ast.AST, ...], bool]] = []
        self.uses: dict[str, set[ast.AST | None]] = {}  # name → the outermost classes using it

    def _scope(self, node: ast.AST) -> None:
        saved, self.caught = self.caught, 0
        self.scopes.append(node)
        self.generic_visit(node)
        self.scopes.pop()
        self.caught = saved

    visit_FunctionDef = visit_AsyncFunctionDef = visit_ClassDef = _scope

    def visit_Try(self, node: ast.Try) -> None:
        catching = any(_catches_value_error(h) for h in node.handlers)
        self.caught += catching
        for stmt in node.body:
            self.visit(stmt)
        self.caught -= catching
        for part in (*node.handlers, *node.orelse, *node.finalbody):
            self.visit(part)

    visit_TryStar = visit_Try

    def visit_Raise(self, node: ast.Raise) -> None:
        if _raises_value_error(node):
            self.found.append((node, tuple(self.scopes), self.caught > 0))
        self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> None:
        classes = [s for s in self.scopes if isinstance(s, ast.ClassDef)]
        self.uses.setdefault(node.id, set()).add(classes[0] if classes else None)


def _documented(scopes: tuple[ast.AST, ...], uses: dict[str, set[ast.AST | None]]) -> bool:
    functions = [s for s in scopes if isinstance(s, _FUNCTIONS)]
    if any(documents_value_error(ast.get_docstring(f)) for f in functions):
        return True
    if not functions:
        return False
    inner = scopes.index(functions[0])
    owner = scopes[inner - 1] if inner > 0 else None
    name = functions[0].name
    if isinstance(owner, ast.ClassDef) and (name in _CLASS_METHODS or name.startswith("_")):
        return documents_value_error(ast.get_docstring(owner))
    if owner is None and name.startswith("_") and len(users := uses.get(name, set())) == 1:
        (cls,) = users
        return cls is not None and documents_value_error(ast.get_docstring(cls))
    return False


def undocumented_sites(source: str) -> list[tuple[int, str]]:
    """``(line, function)`` of every ``raise ValueError`` that is neither caught nor documented."""
    sites = _Sites()
    sites.visit(ast.parse(source))
    out = []
    for node, scopes, caught in sites.found:
        if caught or _documented(scopes, sites.uses):
            continue
        names = [s.name for s in scopes if isinstance(s, (*_FUNCTIONS, ast.ClassDef))]
        out.append((node.lineno, ".".join(names) or "<module>"))
    return out


def _all_undocumented() -> dict[str, list[tuple[int, str]]]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        found = undocumented_sites(path.read_text(encoding="utf-8"))
        if found:
            out[path.relative_to(REPO_ROOT).as_posix()] = found
    return out


def test_no_new_undocumented_value_error() -> None:
    found = _all_undocumented()
    new = {f: s for f, s in found.items() if len(s) > UNDOCUMENTED.get(f, 0)}
    assert not new, (
        f"bare ValueErrors neither re-wrapped nor in a numpydoc Raises section (line, function): {new}"
        " — raise a gaitfit.errors class naming the file or field, or document the programming error"
    )
    done = {f: (n, len(found.get(f, []))) for f, n in UNDOCUMENTED.items() if len(found.get(f, [])) < n}
    assert not done, (
        f"fewer undocumented ValueErrors than listed (listed, now): {done} — lower the count in"
        " tests/test_errors_documented.py, or remove the entry at 0"
    )


_SNIPPET = '''
def undocumented(x):
    if x < 0:
        raise ValueError("x < 0")


def documented(x):
    """Check x.

    Raises
    ------
    TypeError
        If x is not a number.
    ValueError
        If x < 0.
    """
    if x < 0:
        raise ValueError("x < 0")


def only_other_section(x):
    """Check x.

    Notes
    -----
    ValueError is not raised here, it says.
    """
    raise ValueError("x")


def caught(path):
    try:
        if not path:
            raise ValueError("empty")
    except ValueError as exc:
        raise RuntimeError(path) from exc


def caught_elsewhere(path):
    try:
        pass
    except ValueError:
        raise ValueError("in the handler, not re-wrapped")


class Box:
    """A box.

    Raises
    ------
    ValueError
        If the width is negative.
    """

    def __post_init__(self):
        _check(self.width)

    def area(self):
        raise ValueError("a public method needs its own docstring")


def _check(width):
    if width < 0:
        raise ValueError("width")
'''


def test_the_checker_finds_an_undocumented_raise_and_accepts_documented_and_caught_ones() -> None:
    assert undocumented_sites(_SNIPPET) == [
        (4, "undocumented"),
        (28, "only_other_section"),
        (43, "caught_elsewhere"),
        (59, "Box.area"),
    ]


def test_a_private_helper_of_two_classes_needs_its_own_docstring() -> None:
    two = _SNIPPET + '\n\nclass Other:\n    """No raises."""\n\n    def f(self):\n        _check(1)\n'
    assert (64, "_check") in undocumented_sites(two)
