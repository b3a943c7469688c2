"""``saa bench --repeat``: each row the median over the runs, the range in the note."""

from __future__ import annotations

import json

import pytest

from saa.bench import BenchRow
from saa.cli import main
from saa.cli.bench import combine_runs


def test_repeat_reports_the_median_of_the_runs(tmp_path, capsys, monkeypatch):
    calls = []

    def fake_run(quick: bool) -> list[BenchRow]:
        calls.append(quick)
        k = len(calls)
        return [BenchRow("sim", "render", [5.0, 1.0, 3.0][k - 1], 10.0 * k, "note"),
                BenchRow("sim", "other", 2.0)]

    import saa.bench.sim as sim

    monkeypatch.setattr(sim, "run", fake_run)
    out = tmp_path / "b.json"
    assert main(["bench", "--only", "sim", "--quick", "--repeat", "3", "--json", str(out)]) == 0
    assert calls == [True, True, True]
    rows = json.loads(out.read_text())
    assert rows[0]["ms_per_frame"] == 3.0 and rows[0]["baseline_ms"] == 20.0
    assert rows[0]["runs_ms"] == [5.0, 1.0, 3.0]
    assert rows[0]["note"] == "median of 3 runs, 1.00-5.00 ms; note"
    assert rows[1]["note"] == "median of 3 runs, 2.00-2.00 ms"
    assert "median of 3 runs" in capsys.readouterr().out


def test_repeat_out_of_range_is_a_one_line_error(capsys):
    assert main(["bench", "--only", "sim", "--repeat", "0"]) == 2
    assert "--repeat" in capsys.readouterr().err


def test_rows_that_differ_between_runs_are_refused():
    with pytest.raises(RuntimeError, match="differ"):
        combine_runs([[BenchRow("g", "a", 1.0)], [BenchRow("g", "b", 1.0)]])
