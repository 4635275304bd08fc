"""Every figure in the tables of measured results (the README's and the documentation's benchmarks
page) is in benches/RESULTS.md, where the bench that produced it, the machine and the date are written
beside it: a figure that no bench printed fails here."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: a number as the documents write it (11,900, 0.0658, 3.0; a leading minus is the text's), a
#: range's end if it starts one, and its unit
FIGURE = re.compile(
    r"(?<![\w.])(\d[\d,]*(?:\.\d+)?)(?:-(\d[\d,]*(?:\.\d+)?))?"
    r"(?:\s?(frames/s|Mpx/s|M/s|GB/s|ms|µs|us|mm|px|deg|dB|MiB|Hz|x|%|s)(?![\w/]))?"
)


def numbers(text: str) -> set[tuple[str, str]]:
    """Each figure of `text` with its unit ('' for none): both ends of a range take its unit."""
    out = set()
    for first, second, unit in FIGURE.findall(text):
        unit = {"us": "µs"}.get(unit, unit)
        for n in (first, second):
            if n:
                out.add((n.replace(",", ""), unit))
    return out


def held(figure: tuple[str, str], results: set[tuple[str, str]]) -> bool:
    """Whether RESULTS.md holds the figure: the number with its unit, or without one (a table
    cell under a header that names the unit); a figure written without a unit, with any."""
    number, unit = figure
    return (number, unit) in results or (number, "") in results or (not unit and any(n == number for n, _ in results))


DOCUMENTS = ("README.md", "docs/benchmarks.md")


def measured_rows(document: str = "README.md") -> list[tuple[str, str]]:
    """(capability, measured) of each row of the document's table whose last column is
    "measured"."""
    lines = (ROOT / document).read_text(encoding="utf-8").splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("|") and line.rstrip("| ").endswith("measured"))
    rows = []
    for line in lines[head + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        rows.append((cells[0], cells[-1]))
    return rows


def test_the_tables_of_measured_results():
    assert len(measured_rows("README.md")) >= 8 and len(measured_rows("docs/benchmarks.md")) >= 20
    assert all(measured for d in DOCUMENTS for _, measured in measured_rows(d))


@pytest.mark.parametrize(
    "capability, measured", [row for d in DOCUMENTS for row in measured_rows(d)], ids=lambda x: x[:40]
)
def test_each_readme_figure_is_in_the_results(capability, measured):
    results = numbers((ROOT / "benches" / "RESULTS.md").read_text(encoding="utf-8"))
    missing = sorted(f for f in numbers(measured) if not held(f, results))
    assert not missing, f"README figures of {capability!r} that benches/RESULTS.md does not hold: {missing}"


def test_the_check_fails_on_a_figure_no_bench_printed():
    results = numbers((ROOT / "benches" / "RESULTS.md").read_text(encoding="utf-8"))
    assert numbers("about 123,456.789 frames/s") == {("123456.789", "frames/s")}
    assert not held(("123456.789", "frames/s"), results)
    assert held(("0.42", "ms"), {("0.42", "ms")}) and not held(("0.42", "mm"), {("0.42", "ms")})
    # a figure is its number with its unit: 0.42 mm is not 0.42 ms
    assert numbers("0.42 mm, 2.6-3.6x, 5 %") == {("0.42", "mm"), ("2.6", "x"), ("3.6", "x"), ("5", "%")}
