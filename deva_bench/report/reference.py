"""Published numbers in ``results/reference/*.yaml``, shown beside a run with ``--compare``.

A file holds ``source`` (where the numbers come from; ``unknown — to be filled`` when nobody has
checked them yet) and ``tables``: ``{table key: {source, columns: [...], rows: [{method, source,
values, text}]}}`` with values in percent (null = not reported / not filled) and ``text`` for
non-numeric cells (e.g. demos per task). A row's source defaults to its table's, then the file's.
Table keys the report shows beside a run: ``libero``, ``libero_plus``, ``robocasa``, ``yam`` (the
paper's real-world table) and ``partial_credit``; other keys (ablations) are kept for reference.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from deva_bench.errors import UsageError, suggest
from deva_bench.paths import reference_dir

ALL = "paper"  # --compare paper: every reference file


@dataclass(frozen=True)
class RefRow:
    table: str
    method: str
    source: str
    values: dict[str, float | None]
    file: str
    text: dict[str, str] = field(default_factory=dict)  # non-numeric cells, e.g. {"Demos / task": "50"}


def available() -> list[str]:
    return sorted(p.stem for p in reference_dir().glob("*.yaml"))


def load_references(spec: str) -> list[RefRow]:
    """``"paper"`` → every file; else comma-separated file stems. Unknown names → UsageError."""
    names = available() if spec == ALL else [s.strip() for s in spec.split(",") if s.strip()]
    choices = [ALL, *available()]
    rows: list[RefRow] = []
    for name in names:
        path = reference_dir() / f"{name}.yaml"
        if not path.exists():
            raise UsageError(f"unknown reference {name!r}.{suggest(name, choices)} Valid: {', '.join(choices)}")
        rows += _read(path)
    return rows


def _read(path: Path) -> list[RefRow]:
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise UsageError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    file_source = str(doc.get("source", "unknown — to be filled"))
    out = []
    for key, table in (doc.get("tables") or {}).items():
        columns = list(table.get("columns") or [])
        table_source = str(table.get("source") or file_source)
        for row in table.get("rows") or []:
            values = row.get("values") or {}
            bad = [c for c in values if c not in columns]
            if bad:
                raise UsageError(f"{path.name}: table {key}: unknown column {bad[0]!r} (columns: {', '.join(columns)})")
            for c, v in values.items():
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                    raise UsageError(f"{path.name}: table {key}, {row.get('method')}: {c} must be a number or null")
            text = row.get("text") or {}
            if not isinstance(text, dict) or not all(isinstance(v, str) for v in text.values()):
                raise UsageError(f"{path.name}: table {key}, {row.get('method')}: text must map columns to strings")
            out.append(RefRow(table=key, method=str(row.get("method", "?")),
                              source=str(row.get("source") or table_source), values=dict(values),
                              file=path.name, text={str(k): v for k, v in text.items()}))
    return out
