"""Column maps and the CSVs they read: wrong types are one line (never a TypeError), a byte-order mark is not part of
a name, and one file column read as two quantities is refused whether it is named or indexed."""

from __future__ import annotations

import numpy as np
import pytest

from impactid.io.columnmap import ColumnMapError, parse_column_map

from conftest import call, simulated

INDEXED = '''[time]
column = 0
[position]
columns = [1, 2, 3]
[velocity]
columns = [4, 5, 6]
[torque]
columns = [7, 8, 9]
'''

NAMED = '''[csv]
header = true
[time]
column = "time"
[position]
columns = ["p0", "p1", "p2"]
[velocity]
columns = ["v0", "v1", "v2"]
[torque]
columns = ["tq0", "tq1", "tq2"]
'''

HEADER = ["time", "p0", "p1", "p2", "v0", "v1", "v2", "tq0", "tq1", "tq2"]


def _foreign_csv(path, header: bool, bom: bool) -> None:
    log = simulated(3).slice(0, 700)
    rows = np.column_stack([log.t, log.q, log.qd, log.tau_m])
    text = (",".join(HEADER) + "\n" if header else "") + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"
    path.write_text(("\ufeff" if bom else "") + text, encoding="utf-8")


@pytest.mark.parametrize("value", ['["rad"]', "{x = 1}", "1", "true", '"radians"'])
@pytest.mark.parametrize("table", ["time", "position", "velocity", "torque"])
def test_a_unit_of_the_wrong_type_is_one_line(value, table):
    text = INDEXED.replace(f"[{table}]\n", f"[{table}]\nunit = {value}\n")
    with pytest.raises(ColumnMapError, match=rf"map.toml: \[{table}\] unit .* is not one of"):
        parse_column_map(text, "map.toml")


@pytest.mark.parametrize("value", ['["current"]', "{a = 1}", "3"])
def test_a_torque_source_of_the_wrong_type_is_one_line(value):
    with pytest.raises(ColumnMapError, match=r"\[torque\] from must be"):
        parse_column_map(INDEXED.replace("[torque]\n", f"[torque]\nfrom = {value}\n"), "map.toml")


def test_unit_list_through_the_cli_is_exit_2(tmp_path, capsys):
    log = tmp_path / "log.csv"
    _foreign_csv(log, header=False, bom=False)
    cmap = tmp_path / "map.toml"
    cmap.write_text(INDEXED.replace("[position]\n", '[position]\nunit = ["rad"]\n'))
    code, out, err = call(capsys, "identify", str(log), "--columns", str(cmap))
    assert code == 2 and "map.toml: [position] unit ['rad'] is not one of rad, deg" in err and out == "", err


@pytest.mark.parametrize("header", [True, False])
def test_a_byte_order_mark_is_not_part_of_the_first_name_or_number(header, tmp_path, capsys):
    log = tmp_path / "log.csv"
    _foreign_csv(log, header=header, bom=True)
    cmap = tmp_path / "map.toml"
    cmap.write_text(NAMED if header else INDEXED)
    code, out, err = call(capsys, "identify", str(log), "--columns", str(cmap), "--thresholds", "5,5,5", "--json")
    assert code == 0, err


def test_a_native_log_with_a_byte_order_mark_reads_the_same(tmp_path, capsys):
    from impactid.io.log import Log

    plain = tmp_path / "plain.csv"
    simulated(3).slice(0, 700).save(plain)
    marked = tmp_path / "marked.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = Log.load(plain), Log.load(marked)
    np.testing.assert_array_equal(a.tau_m, b.tau_m)
    assert {k: v for k, v in a.meta.items() if k != "source"} == {k: v for k, v in b.meta.items() if k != "source"}


@pytest.mark.parametrize("edit,needle", [
    (lambda t: t.replace('columns = ["p0", "p1", "p2"]', 'columns = [0, "p1", "p2"]'),
     "[time] column = 'time' and [position] columns[0] = 0 are the same column (0)"),
    (lambda t: t.replace('columns = ["tq0", "tq1", "tq2"]', 'columns = ["tq0", "tq1", 3]'),
     "[position] columns[2] = 'p2' and [torque] columns[2] = 3 are the same column (3)"),
])
def test_a_column_named_in_one_field_and_indexed_in_another_is_caught(edit, needle, tmp_path, capsys):
    log = tmp_path / "log.csv"
    _foreign_csv(log, header=True, bom=False)
    cmap = tmp_path / "map.toml"
    cmap.write_text(edit(NAMED))
    code, out, err = call(capsys, "identify", str(log), "--columns", str(cmap))
    assert code == 2 and needle in err and "log.csv" in err, err
