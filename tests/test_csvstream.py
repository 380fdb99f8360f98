"""Result CSV files: one format, written by the helper process or in-process, the same bytes either way."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import mwip_cosim.master.simulation as simulation
from mwip_cosim.csvstream import CsvStream, format_rows
from mwip_cosim.master import write_csv
from mwip_cosim.scenario import simulate_closed_loop

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from([0.0, -0.0, 5e-324, 1e-300])
tables = st.integers(1, 6).flatmap(
    lambda n: arrays(np.float64, st.tuples(st.integers(0, 40), st.just(n)), elements=doubles)
)


@given(tables)
def test_the_rows_are_those_of_numpy_savetxt(data):
    """The format is numpy's ``savetxt(fmt="%.17g", delimiter=",")``, byte for byte (the former writer)."""
    expected = io.StringIO()
    np.savetxt(expected, data, delimiter=",", fmt="%.17g")
    assert format_rows(data.tolist(), data.shape[1]) == expected.getvalue()


@settings(max_examples=30)  # a helper process per example
@given(tables, st.lists(st.integers(1, 7), min_size=1, max_size=8))
def test_the_helper_writes_what_the_in_process_writer_writes(tmp_path_factory, data, cuts):
    """Rows handed over in any chunks: the helper's file equals :func:`write_csv`'s, and nothing else is left."""
    out = tmp_path_factory.mktemp("stream")
    names = [f"c{i}" for i in range(data.shape[1])]
    stream = CsvStream(out / "r.csv", names)
    first = 0
    for cut in cuts:
        stream.feed(data[first : first + cut])
        first += cut
    stream.feed(data[first:])
    assert stream.finish() == out / "r.csv"
    write_csv(out / "w.csv", names, data)
    assert (out / "r.csv").read_bytes() == (out / "w.csv").read_bytes()
    assert sorted(p.name for p in out.iterdir()) == ["r.csv", "w.csv"]


def test_a_helper_that_fails_leaves_nothing_and_says_why(tmp_path):
    stream = CsvStream(tmp_path / "r.csv", ["a", "b"])
    stream.feed(np.zeros((3, 2)))
    stream._send(b"\0" * 5)  # planted: the input ends inside a row
    assert stream.finish() is None
    assert "the input ended inside a row" in stream.error
    assert list(tmp_path.iterdir()) == []


def test_the_run_writes_its_file_itself_when_the_helper_fails(fmus, tmp_path, monkeypatch):
    """A helper that fails (or cannot start): the run's file is the same bytes, written in-process."""
    reference = tmp_path / "helper.csv"
    simulate_closed_loop(fmus, stop_time=0.5, output=reference)

    class Failing(CsvStream):
        def feed(self, rows) -> None:
            super().feed(rows)
            self._send(b"\0")  # every row ends the helper's input inside a row

    monkeypatch.setattr(simulation, "CsvStream", Failing)
    with pytest.warns(UserWarning, match=r"the CSV helper failed \(ValueError: the input ended inside a row"):
        simulate_closed_loop(fmus, stop_time=0.5, output=tmp_path / "fallback.csv")

    def cannot_start(*args, **kwargs):
        raise OSError("planted: no helper process")

    monkeypatch.setattr(simulation, "CsvStream", cannot_start)
    simulate_closed_loop(fmus, stop_time=0.5, output=tmp_path / "in-process.csv")
    monkeypatch.setattr(simulation, "CsvStream", Failing)  # not started at all when switched off
    monkeypatch.setenv(simulation.CSV_HELPER, "0")
    simulate_closed_loop(fmus, stop_time=0.5, output=tmp_path / "switched-off.csv")
    for other in ("fallback.csv", "in-process.csv", "switched-off.csv"):
        assert (tmp_path / other).read_bytes() == reference.read_bytes(), other
    names = ["fallback.csv", "helper.csv", "in-process.csv", "switched-off.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_a_run_that_fails_to_start_leaves_no_file(fmus, tmp_path):
    with pytest.raises(Exception, match="out of range"):
        simulate_closed_loop(fmus, stop_time=0.5, parameters={"plant.mb": -1.0}, output=tmp_path / "r.csv")
    assert list(tmp_path.iterdir()) == []
