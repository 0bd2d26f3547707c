"""results/reference/deva_paper.yaml is a transcription of the DeVA paper's LaTeX source.

Every non-null number in the YAML is checked: rows of a table (found by the caption printed after
its tabular) against that tabular's rows, in order, name and every cell; numbers from the prose
against the quoted fragment, which must stand in the .tex.
"""
import os
import re
import warnings

import pytest
import yaml

from conftest import REPO

YAML = REPO / "results" / "reference" / "deva_paper.yaml"
TEX = os.environ.get("DEVA_PAPER_TEX", str(REPO.parent / "shared" / "reference" / "deva_paper.tex"))


@pytest.fixture(scope="module")
def tex():
    if not os.path.exists(TEX):
        msg = f"DeVA paper LaTeX source not found at {TEX}: the transcription is NOT checked"
        warnings.warn(msg)
        pytest.skip(msg)
    return open(TEX, encoding="utf-8").read()


@pytest.fixture(scope="module")
def doc():
    return yaml.safe_load(YAML.read_text())


def _plain(cell: str) -> str:
    """A LaTeX table cell as text: no \\cite, no \\textbf/\\underline, math names written out."""
    s = re.sub(r"~?\\cite\{[^}]*\}", "", cell)
    s = re.sub(r"\\(?:textbf|underline)\{([^}]*)\}", r"\1", s)
    s = s.replace(r"$\pi_{0.5}$", "pi0.5").replace(r"$\pi_0$", "pi0").replace(r"\_", "_")
    return " ".join(s.split())


def tabular_rows(tex: str, caption: str) -> list[list[str]]:
    """Data rows (cells as plain text) of the last tabular before ``caption``."""
    at = tex.index(caption)
    start = tex.rindex(r"\begin{tabular}", 0, at)
    body = tex[start:tex.index(r"\end{tabular}", start)]
    rows = []
    for raw in body.split("\\\\"):
        lines = [ln for ln in raw.splitlines() if not re.search(r"\\(toprule|midrule|bottomrule|begin\{tabular)", ln)]
        text = " ".join(lines).strip()
        if not text or r"\multicolumn" in text:
            continue
        rows.append([_plain(c) for c in text.split("&")])
    return rows[1:]  # the first is the header


def _num(x) -> str:
    return "-" if x is None else f"{x:g}"


def _same(tex_cell: str, value) -> bool:
    if value is None:
        return tex_cell == "-"
    return tex_cell != "-" and float(tex_cell) == pytest.approx(float(value))


TABLES = [k for k, t in yaml.safe_load(YAML.read_text())["tables"].items() if t.get("tex_caption")]


@pytest.mark.parametrize("key", TABLES)
def test_table_rows_match_the_latex(tex, doc, key):
    table = doc["tables"][key]
    columns = table.get("tex_columns") or table["columns"]
    scale = table.get("tex_scale", 1)
    tex_rows = tabular_rows(tex, table["tex_caption"])
    assert len(tex_rows) == len(table["rows"]), f"{key}: {len(tex_rows)} rows in the paper"
    for tex_row, row in zip(tex_rows, table["rows"]):
        name = "DeVA (ours)" if tex_row[0] == "Ours" else tex_row[0]
        assert row["method"] == name
        assert len(tex_row) == 1 + len(columns), tex_row
        for col, cell in zip(columns, tex_row[1:]):
            if col in (row.get("text") or {}):
                assert row["text"][col] == cell, (key, row["method"], col)
            else:
                v = (row.get("values") or {}).get(col)
                assert _same(cell, None if v is None else v * scale), (key, row["method"], col, cell, v)


def test_every_number_is_checked(doc, tex):
    """Rows outside a captioned table need a quote from the .tex that holds each of their numbers."""
    flat = " ".join(tex.split())
    checked = 0
    for key, table in doc["tables"].items():
        if table.get("tex_caption"):
            continue
        for row in table["rows"]:
            numbers = [v for v in row["values"].values() if v is not None]
            if not numbers:
                continue
            quote = row.get("quote")
            assert quote, f"{key}/{row['method']}: a number without a quote or a table"
            assert " ".join(quote.split()) in flat, f"{key}/{row['method']}: quote not in the paper"
            for v in numbers:
                assert re.search(rf"(?<![\d.])({re.escape(_num(v))}|{re.escape(f'{v:.1f}')})(?![\d])", quote), (key, v)
                checked += 1
    assert checked >= 15


def test_spot_values(doc):
    """A few entries by hand (fails loudly if a row is moved to another table or rescaled)."""
    rows = {(k, r["method"]): r for k, t in doc["tables"].items() for r in t["rows"]}
    assert rows[("libero", "DeVA (ours)")]["values"]["Avg"] == 99.0
    assert rows[("libero", "Cosmos-Policy")]["values"]["Object"] == 100.0
    assert rows[("libero", "UVA")]["values"]["Spatial"] is None
    assert rows[("libero_plus", "DeVA (ours)")]["values"]["Total"] == 80.8
    assert rows[("robocasa", "GR00T-N1 + DreamGen")]["text"]["Demos / task"] == "300 (+10K syn.)"
    assert rows[("yam", "GR00T-n1.6")]["values"]["Handover Marker"] == 88.0
    assert rows[("ablation_backbone", "Action-only model")]["values"]["Success"] == 19.8


def test_reader_loads_every_table():
    from deva_bench.report.reference import load_references

    refs = [r for r in load_references("deva_paper")]
    tables = {r.table for r in refs}
    assert {"libero", "libero_plus", "robocasa", "yam", "ablation_backbone", "convergence"} <= tables
    ours = next(r for r in refs if r.table == "robocasa" and r.method == "DeVA (ours)")
    assert ours.values["Average"] == 72.0 and ours.text["Demos / task"] == "50"
    assert "tab:robocasa" in ours.source
