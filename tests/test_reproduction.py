"""REPRODUCTION.md: every figure it embeds exists, Figs. 4-12 and Table IV are all embedded,
every paper number of docs/experiments.md has its row, and every number in the measured column of its
main table is a number of a CSV under ``docs/figures/`` (as printed: the CSV value formatted with the
same decimals, in the CSV's unit or in milliseconds of a value in seconds)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "REPRODUCTION.md"
FIGURES = ROOT / "docs" / "figures"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _main_table() -> list[list[str]]:
    """The rows of the table headed ``| paper item | paper | measured (...) | verdict |``."""
    lines = REPORT.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| paper item | paper | measured (mean"))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def _csv_rows() -> list[list[float]]:
    """Every row of every CSV under docs/figures as its numbers (``a;b`` lists split)."""
    rows = []
    for path in FIGURES.glob("*.csv"):
        with path.open() as fh:
            for row in csv.reader(fh):
                values = []
                for cell in row:
                    for part in cell.split(";"):
                        try:
                            values.append(float(part))
                        except ValueError:
                            pass
                rows.append(values)
    return rows


def test_every_embedded_figure_exists_and_every_paper_figure_is_embedded():
    text = REPORT.read_text()
    embedded = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert embedded
    for path in embedded:
        assert (ROOT / path).is_file() and (ROOT / path).stat().st_size > 0, path
    names = {Path(p).stem for p in embedded}
    expected = {"fig04_trajectories", "fig05_speed", "fig06_distance", "fig07_snr", "fig08_duration",
                "fig09_quantiles", "fig10_channel", "fig11_flight_energy", "fig12_learning_curves",
                "table4_complexity"}
    assert expected <= names, expected - names


def test_every_paper_number_has_a_row():
    items = " ".join(row[0] for row in _main_table())
    for phrase in ("gain over VDN", "gain over QTRAN", "gain over IDQN", "gain over MAPPO",
                   "fewer iterations to converge than VDN", "than QTRAN", "than IDQN", "than MAPPO",
                   "Fig. 5: at 22 m/s", "Fig. 6: at d = 1000 m", "Fig. 7: at 0 dB", "Fig. 11: at 10 m/s",
                   "mean error at d = 100 m", "Lemma 2's bound"):
        assert phrase in items, phrase
    for method in ("ZD-RL", "VDN", "QTRAN", "IDQN", "MAPPO"):
        for what in ("time per iteration", "iterations to converge", "total time to converge"):
            assert f"Table IV: {method} {what}" in items, (method, what)
    assert "not run" not in " ".join(row[2] for row in _main_table())


def test_every_measured_number_is_in_a_csv():
    """All the numbers of a row's measured cell (mean and interval) come from one CSV row."""
    csv_rows = _csv_rows()
    assert csv_rows
    for row in _main_table():
        measured = row[2].replace(",", "").split(" of ")[0]  # "216 [184, 248] of 320": 320 is the budget
        tokens = NUMBER.findall(measured)
        assert tokens, row

        def printed(values: list[float], token: str) -> bool:
            decimals = len(token.split(".")[1]) if "." in token else 0
            return any(float(f"{scale * v:.{decimals}f}") == float(token) for v in values for scale in (1.0, 1e3))

        assert any(all(printed(values, t) for t in tokens) for values in csv_rows), \
            f"{row[0]}: {measured} is not one row of a CSV under docs/figures"


@pytest.mark.parametrize("name", ["wall_times", "localization", "table4_ratios"])
def test_the_reports_other_tables_have_their_csv(name):
    assert (FIGURES / f"{name}.csv").is_file()
