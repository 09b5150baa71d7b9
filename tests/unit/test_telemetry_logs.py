"""Which files of a log directory are the loop's CSVs."""
from __future__ import annotations

from pathlib import Path

from companion.io.telemetry import loop_logs


def test_loop_logs_are_the_runs_csvs_oldest_first_not_the_logs_beside_them(tmp_path: Path) -> None:
    for name in ("companion-20261222-101500.csv", "companion-20261222-101500.contacts.csv",
                 "companion-20261222-101500.obstacles.csv", "companion-20261222-090000.csv",
                 "companion-20261222-090000.tlog", "other.csv"):
        (tmp_path / name).write_text("t_s\n", encoding="utf-8")
    assert [p.name for p in loop_logs(tmp_path)] == ["companion-20261222-090000.csv", "companion-20261222-101500.csv"]
    assert loop_logs(tmp_path / "nothing-here") == []
