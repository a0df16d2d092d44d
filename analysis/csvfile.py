"""Reading the analysis's CSV files (responses, manual coding sheets, metrics) as text cells with line numbers.

One reader for all of them, so that every file gets the same leniency and the same messages:
- UTF-8 with or without a byte-order mark; other encodings (e.g. Excel's "CSV (Windows)") are an error
  naming the line, with the fix ("save as CSV UTF-8"), never a silent re-decoding of participants' text;
- RFC 4180 quoting (fields may hold commas, quotes and newlines); a record's location is the line it
  starts on, counting the newlines inside quotes; a quote left open is an error at that record;
- the delimiter is a comma; a header line without commas that splits on semicolons (German Excel) or
  tabs uses that delimiter instead; in a semicolon file a decimal comma in numbers is read as a point;
- rows whose every cell is empty, and trailing header columns without a name whose cells are all
  empty (Excel exports), are ignored; a cell with content under a nameless column is an error.
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from morphlab.errors import InputError

ALTERNATIVE_DELIMITERS = (";", "\t")


@dataclass(frozen=True)
class CsvCells:
    frame: pd.DataFrame  # every cell as str, columns named by the header
    where: np.ndarray  # "line N" of each row (the line the record starts on)
    delimiter: str

    @property
    def decimal(self) -> str:
        """The decimal separator of numbers: ',' in semicolon files (German Excel), else '.'."""
        return "," if self.delimiter == ";" else "."


def read_cells(path: str | Path, what: str = "CSV file", required: tuple[str, ...] = ()) -> CsvCells:
    """Read a CSV file into text cells (see the module doc); InputError names the file and line.

    required: column names of which the header must hold at least one (else: no header line).
    """
    data = read_file(path, what)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(
            path,
            line,
            f"expected UTF-8 text, found byte 0x{data[exc.start]:02x} ({exc.reason}); "
            "save the file as 'CSV UTF-8' (Excel) or UTF-8 text",
        ) from None
    if not text.strip():
        raise InputError(path, None, "empty file; expected a header line naming the columns and rows below it")
    first = text.splitlines()[0]
    delimiter = next((d for d in ALTERNATIVE_DELIMITERS if "," not in first and d in first), ",")
    # strict: an unclosed quote is an error, not a field that swallows the rest of the file
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter, strict=True)
    start = 1  # the line the current record starts on
    # csv's default limit of 131,072 characters per field would cut long free reports (raised for this file only)
    limit = csv.field_size_limit(max(csv.field_size_limit(), len(text) + 1))
    try:
        header = next(reader, None)
        if not header or not any(h.strip() for h in header):
            raise InputError(path, 1, "expected a header line naming the columns, found an empty line")
        header = [h.strip() for h in header]
        while header and not header[-1]:  # Excel's trailing empty columns
            header.pop()
        if required and not set(required) & set(header):
            # not quoted: the file may be anything (e.g. a system file given by mistake)
            raise InputError(
                path,
                1,
                f"expected a header line with the columns {', '.join(required)}; the first line names none of "
                f"them ({len(header)} field(s)): is this a {what}, and does it start with its header line?",
            )
        rows, lines = [], []
        start = reader.line_num + 1
        for row in reader:
            if any(cell.strip() for cell in row):
                beyond = [c for c in row[len(header) :] if c.strip()]
                if len(row) < len(header) or beyond:
                    raise InputError(
                        path,
                        start,
                        f"expected {len(header)} fields (as in the header), found "
                        f"{len(row)}" + (f": {beyond[0]!r} lies beyond the last named column" if beyond else ""),
                    )
                rows.append(row[: len(header)])
                lines.append(start)
            start = reader.line_num + 1
    except csv.Error as exc:
        raise InputError(
            path,
            start,
            f"not valid CSV: {exc} (a quote opened in this record is not closed, "
            "or a closing quote is not followed by the delimiter)",
        ) from None
    finally:
        csv.field_size_limit(limit)
    unnamed = [i + 1 for i, h in enumerate(header) if not h]
    if unnamed:
        raise InputError(path, 1, f"header column {unnamed[0]} has no name")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise InputError(path, 1, f"duplicate column names in the header: {', '.join(dup)}")
    frame = pd.DataFrame(rows, columns=header, dtype=object)
    return CsvCells(frame, np.array([f"line {n}" for n in lines], dtype=object), delimiter)


def check_input(path: str | Path, what: str) -> Path:
    """An input file that exists, is a regular file and can be read; InputError otherwise."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, None, f"{what} not found")
    if not path.is_file():
        raise InputError(path, None, f"expected a {what}, found {'a folder' if path.is_dir() else 'no regular file'}")
    if not os.access(path, os.R_OK):
        raise InputError(path, None, f"cannot read the {what}: permission denied")
    return path


def read_file(path: str | Path, what: str) -> bytes:
    """The bytes of an input file (see `check_input`)."""
    try:
        return check_input(path, what).read_bytes()
    except OSError as exc:
        raise InputError(path, None, f"cannot read the {what}: {exc.strerror}") from None


def stripped(frame: pd.DataFrame) -> pd.DataFrame:
    """Text cells without surrounding white space."""
    return frame.apply(lambda col: col.str.strip())


def numbers(cells: pd.Series, decimal: str = ".") -> pd.Series:
    """Text cells (already stripped) as floats, NaN where empty or not a number."""
    if decimal != ".":
        cells = cells.str.replace(decimal, ".", regex=False)
    return pd.to_numeric(cells, errors="coerce").astype(float)
