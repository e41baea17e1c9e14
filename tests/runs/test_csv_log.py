"""The training log's CSV: a torn last line is dropped, and a log from before a column was added is resumed
with the new column (empty in its old rows) rather than refused."""

import pytest

from pushgrasp.runs.logs import CSV_COLUMNS, CsvLog, read_csv_rows, truncate_csv


def test_a_log_from_before_a_column_was_added_gains_it(tmp_path):
    old_columns = [c for c in CSV_COLUMNS if c != "wall_time"]
    path = tmp_path / "log.csv"
    path.write_text(",".join(old_columns) + "\n" + ",".join("1" for _ in old_columns) + "\n")
    assert truncate_csv(path, 1, CSV_COLUMNS) == 1
    (row,) = read_csv_rows(path)
    assert list(row) == list(CSV_COLUMNS) and row["wall_time"] == "" and row["iteration"] == "1"
    log = CsvLog(path)
    log.write({"iteration": 2, "wall_time": 1.5})
    log.close()
    assert [r["iteration"] for r in read_csv_rows(path)] == ["1", "2"]


def test_a_torn_last_line_is_dropped_and_another_files_header_refused(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text(",".join(CSV_COLUMNS) + "\n" + ",".join("0" for _ in CSV_COLUMNS) + "\n1,2,")
    log = CsvLog(path)
    assert log.rows == 1
    log.close()
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="has columns \\['a', 'b'\\]"):
        truncate_csv(tmp_path / "other.csv", 1, CSV_COLUMNS)
