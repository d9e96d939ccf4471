"""The pre-registration page (docs/preregistration.md) and the constants of darom.results.claims say the
same: every constant the page names appears there with its value, and every design constant is on the page."""
import re
from pathlib import Path

from darom.results import claims

PAGE = Path(__file__).resolve().parents[1] / "docs" / "preregistration.md"


def _numbers(text: str) -> set[float]:
    return {float(x.replace(",", "")) for x in re.findall(r"(?<![\w.])\d[\d,]*(?:\.\d+)?", text)}


def _value_row(text: str, name: str) -> str:
    """The page's line (a table row) that names the constant ``name`` in backticks."""
    lines = [line for line in text.splitlines() if f"`{name}`" in line]
    assert lines, f"docs/preregistration.md does not name {name}"
    return lines[0]


def test_every_design_constant_is_on_the_page_with_its_value():
    text = PAGE.read_text()
    for name, value in claims.DESIGN.items():
        row = _value_row(text, name)
        values = value if isinstance(value, tuple) else (value,)
        numbers = _numbers(row)
        for v in values:
            assert float(v) in numbers, f"{name} = {value} in darom.results.claims, the page's row says: {row}"


def test_the_page_states_alpha_split_and_the_first_group():
    text = PAGE.read_text()
    k = len(claims.INTERIMS)
    assert f"α/K = {claims.ALPHA / k:g}" in text
    assert f"seeds 0–{claims.FIRST_GROUP[-1]}" in text and claims.FIRST_GROUP == tuple(range(claims.INTERIMS[0]))
    assert f"pending (first interim at n = {claims.INTERIMS[0]})" in text
    assert f"open (next interim at n = {claims.INTERIMS[1]})" in text
