"""docs/results.md and the README's headline table are what `flowtrack results` makes of the
committed data in docs/data/, and the check notices when a number in the data changes."""

import csv
import json
import shutil

from conftest import ROOT

from flowtrack.sim.tools import results_page
from flowtrack.sim.tools.results_page import BEGIN, DATA, END, PAGE, README


def test_the_committed_page_and_readme_are_what_the_data_gives():
    for path, text in results_page.expected(ROOT).items():
        assert path.read_text(encoding="utf-8") == text, (
            f"{path.relative_to(ROOT)} is not what docs/data gives: run `flowtrack results`"
        )


def test_every_data_file_names_its_commit_machine_and_command():
    data = ROOT / DATA
    files = [p for p in data.iterdir() if not p.name.endswith(".meta.json")]
    assert len(files) >= 5
    page = (ROOT / PAGE).read_text(encoding="utf-8")
    for p in files:
        meta = json.loads((data / f"{p.name}.meta.json").read_text(encoding="utf-8"))
        assert meta["commit"] and meta["machine"] and meta["command"].startswith(("flowtrack ", "for "))
        assert f"docs/data/{p.name}" in page and meta["command"] in page


def test_the_readme_holds_the_headline_table_between_its_markers():
    readme = (ROOT / README).read_text(encoding="utf-8")
    block = readme.split(BEGIN, 1)[1].split(END, 1)[0]
    assert "| all scenarios | lgvf-ifds |" in block and "| demo | oracle (file seed) |" in block
    assert len(readme.splitlines()) <= 150


def _copy(tmp_path):
    for name in (PAGE, README):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, tmp_path / name)
    shutil.copytree(ROOT / DATA, tmp_path / DATA)
    return tmp_path


def test_check_fails_when_a_number_of_the_data_changes(tmp_path, capsys):
    root = _copy(tmp_path)
    assert results_page.main(["--check", "--root", str(root)]) == 0
    path = root / DATA / "ablation.csv"
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    hit = next(
        r
        for r in rows
        if (r["kind"], r["scenario"], r["mode"], r["metric"])
        == ("mean", "all scenarios", "optimised", "planner_ms_mean")
    )
    hit["value"] = str(float(hit["value"]) + 0.5)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    capsys.readouterr()
    assert results_page.main(["--check", "--root", str(root)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert [line.split(":")[0] for line in err] == ["docs/results.md", "README.md"]
    assert all("lines differ from docs/data" in line for line in err)
    # Regenerating brings page and README back in line with the edited data.
    assert results_page.main(["--root", str(root)]) == 0
    assert results_page.main(["--check", "--root", str(root)]) == 0
    assert "| all scenarios | lgvf-ifds | 0/180 | 35.3 (15.7) | 4.58 (146/180) | – | 0.87 |" in (
        root / README
    ).read_text(encoding="utf-8")


def test_check_fails_when_the_page_is_edited_by_hand(tmp_path, capsys):
    root = _copy(tmp_path)
    page = root / PAGE
    page.write_text(
        page.read_text(encoding="utf-8").replace("| demo | aerosonde | 0 |", "| demo | aerosonde | 1 |"),
        encoding="utf-8",
    )
    assert results_page.main(["--check", "--root", str(root)]) == 1
    assert "docs/results.md: 2 lines differ" in capsys.readouterr().err


def test_a_root_without_data_is_a_usage_error(tmp_path, capsys):
    assert results_page.main(["--check", "--root", str(tmp_path)]) == 2
    assert "is not a folder" in capsys.readouterr().err
