"""The rule of ``puma_fuzzy._lean``: a lean function reaches only lean or inlined functions.

numba compiles an unflagged callee with its caller's flags (``_nrt=False`` included) and keeps
that version, in memory and in the cache, for every caller: a reference-counted caller that
later gets a lean-compiled copy releases views it never held (a heap corruption). Checked on
the source: every call from a lean function (or a function it inlines) to a numba function of
the package goes to a lean, inlined or separately compiled (intrinsic, stage) function.
"""

from __future__ import annotations

import ast
from pathlib import Path

import puma_fuzzy

PACKAGE = Path(puma_fuzzy.__file__).parent


def _kind(decorators: list[str]) -> str | None:
    for d in decorators:
        if d.startswith(("lean", "_lean")):
            return "lean"
    for d in decorators:
        if "inline" in d and "always" in d:
            return "inline"
    for d in decorators:
        if d.startswith("njit"):
            return "unflagged"
        if d.startswith(("intrinsic", "gain_stage", "law_stage", "_lazy_stage")):
            return "separate"
    return None


def _functions() -> dict[str, tuple[str, ast.FunctionDef, str]]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef):
                kind = _kind([ast.unparse(d) for d in node.decorator_list])
                if kind is not None:
                    out[node.name] = (kind, node, path.name)
    return out


def _callees(node: ast.AST) -> set[str]:
    names = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Call):
            f = n.func
            if isinstance(f, ast.Attribute):
                names.add(f.attr)
            elif isinstance(f, ast.Name):
                names.add(f.id)
    return names


def test_lean_functions_reach_only_lean_or_inlined_numba_functions():
    funcs = _functions()
    lean = [name for name, (kind, _, _) in funcs.items() if kind == "lean"]
    assert len(lean) > 20  # the kernel, its stages, the fuzzy engine's per-sample kernels
    bad, seen, todo = [], set(), list(lean)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for callee in _callees(funcs[name][1]):
            if callee not in funcs:
                continue
            kind = funcs[callee][0]
            if kind == "unflagged":
                bad.append(f"{funcs[name][2]}:{name} -> {funcs[callee][2]}:{callee}")
            elif kind in ("lean", "inline"):
                todo.append(callee)
    assert not bad, f"lean code calls unflagged numba functions: {bad}"


def test_the_rule_sees_an_unflagged_callee(tmp_path, monkeypatch):
    """The check itself: an unflagged callee under a lean caller is found."""
    src = "@lean\ndef a(x):\n    return b(x)\n\n\n@njit(cache=True)\ndef b(x):\n    return x\n"
    nodes = {n.name: n for n in ast.parse(src).body}
    assert _kind([ast.unparse(d) for d in nodes["a"].decorator_list]) == "lean"
    assert _kind([ast.unparse(d) for d in nodes["b"].decorator_list]) == "unflagged"
    assert _callees(nodes["a"]) == {"b"}
