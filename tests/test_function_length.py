"""No library function is longer than a screen (issue 14 item 4).

Reference: the project's standard "functions that do one job and fit on a screen
(<= ~80 code lines)". A *code line* is a source line of the function that holds a token
other than a comment, the docstring or a line break: blank lines, comment lines and the
docstring do not count; a statement spread over several lines counts each line. Nested
functions count in their parent (they are part of its body) and are also checked alone.
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "carfuse"
MAX_CODE_LINES = 80

# Functions allowed over the limit, each with its reason: none today (the fusion
# package's four, the CDKF kernel among them, were split for issue 14 item 4). An entry
# is ``qualified name -> reason`` and leaves the list when the function is short again.
ALLOWED: dict[str, str] = {}


def _code_lines(path: Path) -> set[int]:
    """Line numbers of ``path`` that hold code (not a comment, not blank, not a docstring)."""
    text = path.read_text(encoding="utf-8")
    docstring_lines: set[int] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                docstring_lines.update(range(body[0].lineno, body[0].end_lineno + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type in skip or tok.type == tokenize.ENDMARKER:
            continue
        for line in range(tok.start[0], tok.end[0] + 1):
            if line not in docstring_lines:
                lines.add(line)
    return lines


def function_lengths() -> dict[str, int]:
    """``{qualified name: code lines}`` of every function and method of the library."""
    out: dict[str, int] = {}
    for path in sorted(SRC.rglob("*.py")):
        module = ".".join(path.relative_to(SRC.parent).with_suffix("").parts)
        module = module.removesuffix(".__init__")
        code = _code_lines(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))

        def visit(node: ast.AST, prefix: str, code: set[int] = code) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                    name = f"{prefix}.{child.name}"
                    start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                    span = range(start, child.end_lineno + 1)
                    out[name] = sum(1 for line in span if line in code)
                    visit(child, name)
                elif isinstance(child, ast.ClassDef):
                    visit(child, f"{prefix}.{child.name}")

        visit(tree, module)
    return out


LENGTHS = function_lengths()


def test_counter_counts_code_only(tmp_path):
    # Reference: a hand-counted function (def line, 2 statements over 3 lines, return).
    src = tmp_path / "m.py"
    src.write_text(
        'def f(x):\n    """Doc.\n\n    More doc.\n    """\n\n    # comment\n'
        "    y = (x +\n         1)\n    z = y  # trailing\n\n    return z\n"
    )
    code = _code_lines(src)
    assert sorted(code) == [1, 8, 9, 10, 12]


def test_library_has_functions():
    assert len(LENGTHS) > 200  # the walk found the library


def test_allow_list_is_current():
    # An entry that is no longer long (or gone) must leave the list.
    short = sorted(n for n in ALLOWED if LENGTHS.get(n, 0) <= MAX_CODE_LINES)
    assert not short, f"short now (or gone), remove from ALLOWED: {short}"


def test_no_function_longer_than_a_screen():
    long = {n: c for n, c in LENGTHS.items() if c > MAX_CODE_LINES and n not in ALLOWED}
    listing = "\n".join(f"  {n}: {c}" for n, c in sorted(long.items(), key=lambda kv: -kv[1]))
    assert not long, f"functions over {MAX_CODE_LINES} code lines (split them):\n{listing}"
