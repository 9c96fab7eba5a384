"""A study's output folder: one row file per finished case, the results table, the lock.

```
OUT/study.json           the study's name and source, and the cases' ids in order
OUT/rows/ID.json         a finished case's row (written whole when the case completes: the resume point)
OUT/cases/ID/            its outputs (inputs/program.toml, inputs/tool.toml, teach.mcap, report.json, ...)
OUT/results.parquet      one row per case, in the study's order (pyarrow)
OUT/results.csv          the same (lists as JSON text, null as an empty field)
OUT/summary.html         figures by axis (wtp.sweep.summary)
```

A row is complete when it parses, has a status and every figure of the study; a case whose outputs are
kept also needs its folder. Table columns: `case`, `index`, each axis, each figure, `seed`, `wtp_version`,
`status` (ok | failed), `error`, `ended_by`, `seconds`, `outputs` (the case folder, relative to OUT).
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from wtp.errors import WtpError
from wtp.files import FolderLock, FolderLocked, write_bytes_atomic, write_json_atomic, write_text_atomic
from wtp.sweep.study import Case, Study

STATUSES = ("ok", "failed")
CASE_FIELDS = ("seed", "wtp_version", "status", "error", "ended_by", "seconds", "outputs")
TEXT_FIELDS = ("case", "wtp_version", "status", "error", "ended_by", "outputs")
"""The columns of strings (null where a case has none): one type, whether or not a case failed."""


class ResultStore:
    """The rows of one study in OUT; opening it takes OUT's lock (one sweep writes a folder at a time)."""

    def __init__(self, out: Path, study: Study):
        self.out, self.study = Path(out), study
        self.rows_dir, self.cases_dir = self.out / "rows", self.out / "cases"
        try:
            self.rows_dir.mkdir(parents=True, exist_ok=True)
            self.cases_dir.mkdir(exist_ok=True)
        except OSError as error:
            raise WtpError(f"--out {out}: cannot write there ({error.strerror})") from None
        try:
            self._lock = FolderLock(self.out, "sweep", name=".lock")
        except FolderLocked as locked:
            raise WtpError(f"--out {out}: another wtp sweep is writing this folder ({locked.holder}); wait for it "
                           f"to end") from None
        marker = self.out / "study.json"
        if marker.is_file():
            try:
                previous = json.loads(marker.read_text(encoding="utf-8")).get("name")
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                previous = None
            if previous not in (None, study.name):
                self.close()
                raise WtpError(f"--out {out}: holds the results of study {previous!r}, not {study.name!r}; "
                               f"choose another folder")
        write_json_atomic(marker, {"format": "wtp.sweep", "version": 1, "name": study.name, "source": study.source,
                                   "cases": [case.id for case in study.cases]})

    def close(self) -> None:
        self._lock.release()

    def case_folder(self, case: Case) -> Path:
        return self.cases_dir / case.id

    def finished(self, case: Case, figures_only: bool) -> dict | None:
        """The case's row if it is complete (see the module docstring), else None."""
        try:
            row = json.loads((self.rows_dir / f"{case.id}.json").read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None
        if not isinstance(row, dict) or row.get("status") not in STATUSES:
            return None
        if any(figure not in row for figure in self.study.figures):
            return None
        if row["status"] == "ok" and not figures_only and not (self.case_folder(case) / "report.json").is_file():
            return None
        return row

    def save(self, case: Case, result: dict, figures_only: bool) -> dict:
        """The case's full row from a worker's result, written whole; returns it."""
        row = {"case": case.id, "index": case.index, **case.values}
        for figure in self.study.figures:
            row[figure] = result.get(figure)
        row.update({"seed": case.seed, "wtp_version": result.get("wtp_version"), "status": result["status"],
                    "error": result.get("error"), "ended_by": result.get("ended_by"),
                    "seconds": result.get("seconds"),
                    "outputs": None if figures_only or result["status"] != "ok" else f"cases/{case.id}"})
        if result.get("traceback"):
            row["traceback"] = result["traceback"]
        write_json_atomic(self.rows_dir / f"{case.id}.json", row)
        return row


def columns(study: Study) -> list[str]:
    names = ["case", "index", *study.axes, *study.figures, *CASE_FIELDS]
    return list(dict.fromkeys(names))  # a `seed` axis is the seed column


def write_tables(out: Path, study: Study, rows: list[dict]) -> tuple[Path, Path]:
    """OUT/results.parquet and OUT/results.csv of `rows` (in the study's order), each written whole."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from wtp.report.checks import NUMERIC_KEYS

    names = columns(study)
    text = set(TEXT_FIELDS) | {name for name in study.figures if name not in NUMERIC_KEYS}
    table = pa.table({name: _arrow_column([row.get(name) for row in rows], name in text) for name in names})
    buffer = pa.BufferOutputStream()
    pq.write_table(table, buffer)
    parquet = out / "results.parquet"
    write_bytes_atomic(parquet, buffer.getvalue().to_pybytes())
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        writer.writerow([_csv_cell(row.get(name)) for name in names])
    csv_path = out / "results.csv"
    write_text_atomic(csv_path, text.getvalue())
    return parquet, csv_path


def _arrow_column(values: list, text: bool = False):
    """A typed column (number, string, bool, list of numbers); anything mixed as JSON text. `text`: a column of
    strings, also when every value is null (it was a column of floats then, strings once a case failed)."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if text and all(isinstance(v, str) for v in present):
        return pa.array(values, type=pa.string())
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if any(isinstance(v, bool) for v in present):
        return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())
    if present and all(isinstance(v, int) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, (int, float)) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    if all(isinstance(v, str) for v in present):
        return pa.array(values, type=pa.string())
    if all(isinstance(v, list) and all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)) for x in v)
           for v in present):
        return pa.array([None if v is None else [None if x is None else float(x) for x in v] for v in values],
                        type=pa.list_(pa.float64()))
    return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def read_table(path: Path) -> list[dict]:
    """The rows of a results.parquet (for tests and further analysis)."""
    import pyarrow.parquet as pq

    return pq.read_table(os.fspath(path)).to_pylist()
