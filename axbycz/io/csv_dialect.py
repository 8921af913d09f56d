"""The rows of a CSV file as its writer meant them: encoding, delimiter and decimal mark.

Spreadsheets and controllers write CSV in several dialects: UTF-8 (with or without a byte-order
mark) or UTF-16 (Excel's "Unicode text", with a BOM); commas, semicolons (European locales,
where the comma is the decimal mark), tabs or bars between fields.  :func:`csv_rows` reads
each of them; a file in another encoding is refused naming the line and the byte.  What was
assumed beyond plain UTF-8 with commas is returned as notes.
"""
from __future__ import annotations

import codecs
import csv
import os
import re

from axbycz.errors import DataFormatError

__all__ = ["csv_rows", "DELIMITERS"]

#: Field separators recognized in a header line, in order of preference.
DELIMITERS = (",", ";", "\t", "|")
_BOMS = ((codecs.BOM_UTF32_LE, "utf-32"), (codecs.BOM_UTF32_BE, "utf-32"), (codecs.BOM_UTF8, "utf-8-sig"),
         (codecs.BOM_UTF16_LE, "utf-16"), (codecs.BOM_UTF16_BE, "utf-16"))
_DECIMAL_COMMA = re.compile(r"^\s*[-+]?\d+,\d+([eE][-+]?\d+)?\s*$")


def _text(path: str) -> tuple:
    """(text, encoding) of the file: by its byte-order mark, else UTF-8 (refused naming the
    first byte that is not)."""
    if os.path.isdir(path):
        raise DataFormatError(f"{path}: is a folder, not a CSV file")
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise DataFormatError(f"{path}: no such file") from None
    enc = next((e for bom, e in _BOMS if data.startswith(bom)), "utf-8")
    if enc == "utf-8" and b"\x00" in data:            # valid UTF-8, but no text file holds NUL
        line = data.count(b"\n", 0, data.index(b"\x00")) + 1
        raise DataFormatError(f"{path}: line {line}: NUL bytes: the file looks UTF-16 without a byte-order mark "
                              f"(or is not text); save it as UTF-8")
    try:
        return data.decode(enc), enc
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        byte = data[exc.start:exc.start + 1].hex()
        raise DataFormatError(f"{path}: line {line}: byte 0x{byte} is not {enc.upper()} (latin-1 or cp1252?); "
                              f"save the file as UTF-8") from None


def csv_rows(path: str) -> tuple:
    """([(file line, cells), ...] of the non-blank rows, notes).

    The delimiter is the first of DELIMITERS found in the first non-blank line (a comma when
    none is: a single-column file); with a delimiter other than the comma, cells that are
    numbers with a decimal comma (``-0,54``) are read with a decimal point."""
    text, enc = _text(path)
    notes = []
    if enc not in ("utf-8", "utf-8-sig"):
        notes.append(f"{path}: read as {enc.upper()} (its byte-order mark)")
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    delim = next((d for d in DELIMITERS if d in first), ",")
    reader = csv.reader(text.splitlines(keepends=True), delimiter=delim)
    rows = []
    try:
        for r in reader:
            if any(c.strip() for c in r):
                rows.append((reader.line_num, r))
    except csv.Error as exc:          # e.g. a field over the csv module's size limit
        raise DataFormatError(f"{path}: line {reader.line_num} or after: not a CSV row ({exc})") from None
    if delim != ",":
        name = {";": "semicolons", "\t": "tabs", "|": "bars"}[delim]
        fixed = 0
        for _, r in rows:
            for i, c in enumerate(r):
                if _DECIMAL_COMMA.match(c):
                    r[i] = c.replace(",", ".")
                    fixed += 1
        notes.append(f"{path}: fields separated by {name}" + (", decimal commas read as points" if fixed else ""))
    return rows, notes
