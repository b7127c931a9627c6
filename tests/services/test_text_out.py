"""Spreadsheet cells (issue 21 row 3): text cannot start a formula; numbers stay numbers."""

from __future__ import annotations

import csv
import io

import pytest

from forceskill.services.text_out import attachment, spreadsheet_cell, spreadsheet_row


@pytest.mark.parametrize("text", ["=1+1", "+1", "-1", "@A1", "\tx", "\rx", '=HYPERLINK("u")'])
def test_text_starting_a_formula_gets_an_apostrophe(text):
    assert spreadsheet_cell(text) == "'" + text


@pytest.mark.parametrize("value", ["S01-1", "a=b", "", " =1", "'=1", -0.25, 3, None, 1e-05])
def test_other_text_and_every_number_pass_unchanged(value):
    assert spreadsheet_cell(value) == value


def test_a_csv_row_keeps_negative_numbers_numeric():
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(spreadsheet_row(("-1+2", -0.25, 7, "")))
    assert out.getvalue() == "'-1+2,-0.25,7,\n"


@pytest.mark.parametrize(
    ("stem", "header"),
    [
        ("cohort-Year 1", 'attachment; filename="cohort-Year_1.xlsx"'),
        ('a"; filename=evil.exe', 'attachment; filename="a_filename_evil.exe.xlsx"'),
        ("../../etc/passwd", 'attachment; filename="etc_passwd.xlsx"'),
        ("é\r\nX-Injected: 1", 'attachment; filename="X-Injected_1.xlsx"'),
        ("...", 'attachment; filename="export.xlsx"'),
    ],
)
def test_a_download_name_keeps_only_safe_characters(stem, header):
    assert attachment(stem, "xlsx") == header
