"""docs/plant_families: the page is its data's rendering, and its rates are counted from its sweep files."""
import csv
from pathlib import Path

from rabbit_lab.pages import read_page, read_tables, render

ROOT = Path(__file__).resolve().parents[1]


def _walked(rows, ctl):
    mine = [r for r in rows if r["controller"] == ctl]
    return sum(int(r["steps_walked"]) == int(r["steps"]) for r in mine), len(mine)


def _check(docs: Path, n_plants: int):
    from rabbit_lab.experiments.plant_families import CONTROLLERS, TYPES

    md, data = docs / "plant_families.md", docs / "plant_families.json"
    assert md.read_text() == render(read_page(data))
    rows = list(csv.DictReader(open(docs / "plant_families" / "family.csv")))
    tables = read_tables(data)
    first = next(v for k, v in tables.items() if k.startswith("1."))
    for ctl in CONTROLLERS:  # every rate is counted from the sweep's rows
        k, n = _walked(rows, ctl)
        assert n == n_plants
        row = next(r for r in first if r["controller"] == ctl)
        assert row["walked"] == f"{k}/{n}"
    second = next(v for k, v in tables.items() if k.startswith("2."))
    assert [r["mismatch"] for r in second] == [what for what, _ in TYPES]


def test_the_generator_writes_its_page_from_its_sweeps(tmp_path):
    from rabbit_lab.experiments.plant_families import main

    assert main(["--docs", str(tmp_path), "--plants", "2", "--plants-per-type", "1", "--steps", "1",
                 "--workers", "1"]) == 0
    _check(tmp_path, 2)
    assert (tmp_path / "plant_families" / "family.png").stat().st_size > 0
    # --render re-renders from the data alone
    (tmp_path / "plant_families.md").write_text("stale")
    assert main(["--docs", str(tmp_path), "--render"]) == 0
    _check(tmp_path, 2)


def test_the_shipped_page_is_its_data():
    page = read_page(ROOT / "docs" / "plant_families.json")
    _check(ROOT / "docs", page["data"]["plants"])
