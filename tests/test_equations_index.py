"""docs/equations.md maps every paper equation (1)-(65) to symbols that exist."""

import importlib
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "equations.md"
ROW = re.compile(r"^\|\s*([^|]+?)\s*\|[^|]*\|\s*(.+?)\s*\|\s*$")
SYMBOL = re.compile(r"`(carfuse[\w.]*):(\w+)`")


def _rows():
    for line in DOC.read_text().splitlines():
        m = ROW.match(line)
        if m and SYMBOL.search(m.group(2)):
            yield m.group(1), SYMBOL.findall(m.group(2))


def _equations(label: str) -> set[int]:
    nums = [int(n) for n in re.findall(r"\((\d+)\)", label)]
    if "–" in label and len(nums) == 2:
        return set(range(nums[0], nums[1] + 1))
    return set(nums)


def test_every_equation_has_a_row():
    covered = set().union(*(_equations(label) for label, _ in _rows()))
    assert sorted(set(range(1, 66)) - covered) == []


@pytest.mark.parametrize(
    "module, name", sorted({sym for _, syms in _rows() for sym in syms}), ids=lambda v: str(v)
)
def test_listed_symbol_exists(module, name):
    assert hasattr(importlib.import_module(module), name), f"{module} has no {name}"
