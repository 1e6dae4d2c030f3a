"""The CSV rows formatted for a whole array (``core/text_rows``) are, byte for byte, the
rows Python's formatting writes one at a time (``format_nanoseconds`` and ``%.9f``):
ties and near-ties of the rounding, signed zeros, tiny and large values, NaN and
infinities, negative and extreme stamps (issue 28: the CSV of ``estimate`` unchanged)."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ukf_orientation.core.text_rows import format_row, format_rows
from ukf_orientation.core.timestamps import format_nanoseconds


def _plain(ns, values) -> str:
    """What ``estimate`` wrote before: one f-string a row."""
    return "".join(f"{format_nanoseconds(n)}," + ",".join(f"{v:.9f}" for v in row) + "\n"
                   for n, row in zip(np.asarray(ns).tolist(), np.asarray(values).tolist()))


EDGES = [0.0, -0.0, 1.0, -1.0, 0.5, 1 / 1024, -3 / 1024, 5 / 2048, 0.5e-9, 1.5e-9, -2.5e-9,
         0.9999999995, 0.99999999949999, 0.12345678950000001, 999.9999999995,
         999.99999999949, -999.9999999996, 999.99999999, 1000.0, -1000.0, 123456.789,
         1e300, -1e-300, 5e-324, -5e-324, 1e-10, -1e-10, np.nan, -np.nan, np.inf, -np.inf,
         np.nextafter(0.5e-9, 1.0), np.nextafter(0.5e-9, 0.0)]


def test_edge_values_and_stamps_are_python_s_text():
    rng = np.random.default_rng(0)
    v = np.array(EDGES + list(rng.choice(EDGES, 3 * 64 - len(EDGES) % 3)))
    v = v[: v.size - v.size % 3].reshape(-1, 3)
    ns = rng.integers(-2**63, 2**63 - 1, v.shape[0], dtype=np.int64)
    ns[:8] = [0, -1, 1, -(2**63), 2**63 - 1, -1_500_000_000, 999_999_999, -999_999_999]
    assert format_rows(ns, v) == _plain(ns, v)


def test_an_hour_of_unit_quaternions_is_python_s_text():
    """The case estimate writes: unit quaternions, 10 ms stamps; with values that are
    exact ties of the rounding (odd multiples of 2⁻¹⁰) sprinkled in."""
    rng = np.random.default_rng(1)
    n = 200_000
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    q[rng.integers(0, n, 500), rng.integers(0, 4, 500)] = (2 * rng.integers(0, 512, 500)
                                                            + 1) / 1024
    q[:3] = [1.0, 0.0, 0.0, 0.0]
    ns = 1_700_000_000 * 10**9 + 10_000_000 * np.arange(n, dtype=np.int64)
    assert format_rows(ns, q) == _plain(ns, q)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(-2**63, 2**63 - 1),
                          st.lists(st.floats(allow_nan=True, allow_infinity=True,
                                             width=64), min_size=4, max_size=4)),
                min_size=1, max_size=40))
def test_any_rows_are_python_s_text(rows):
    ns = np.array([r[0] for r in rows], dtype=np.int64)
    v = np.array([r[1] for r in rows], dtype=np.float64)
    assert format_rows(ns, v) == _plain(ns, v)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(min_value=-1.0, max_value=1.0, width=64), min_size=4,
                max_size=4 * 50).filter(lambda x: len(x) % 4 == 0))
def test_quaternion_range_values_are_python_s_text(vals):
    v = np.array(vals).reshape(-1, 4)
    ns = np.arange(v.shape[0], dtype=np.int64) * 123_456_789
    assert format_rows(ns, v) == _plain(ns, v)


def test_empty_and_one_row():
    assert format_rows(np.zeros(0, np.int64), np.zeros((0, 4))) == ""
    assert format_rows([5], [[0.25, -0.5, 1e-12, -1e-12]]) == format_row(5, [0.25, -0.5, 1e-12,
                                                                             -1e-12])
    assert format_row(-1_500_000_000, [0.5]) == "-1.500000000,0.500000000\n"


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(min_value=-9e9, max_value=9e9, width=64), min_size=1,
                max_size=60))
def test_seconds_to_nanoseconds_array_is_the_scalar_function(ts):
    from ukf_orientation.core.timestamps import (seconds_to_nanoseconds,
                                                 seconds_to_nanoseconds_array)

    got = seconds_to_nanoseconds_array(ts)
    assert got.dtype == np.int64
    assert got.tolist() == [seconds_to_nanoseconds(t) for t in ts]


def test_seconds_to_nanoseconds_array_edges():
    import pytest

    from ukf_orientation.core.timestamps import (seconds_to_nanoseconds,
                                                 seconds_to_nanoseconds_array)

    ts = [0.0, -0.0, 0.5e-9, 1.5e-9, 2.5e-9, -0.5e-9, 1.9999999999, -1.9999999999, 5e-324,
          1.7e9 + 0.0049999995, 9.1e9]                    # the last: the scalar path
    assert seconds_to_nanoseconds_array(ts).tolist() == [seconds_to_nanoseconds(t) for t in ts]
    with pytest.raises(ValueError):
        seconds_to_nanoseconds_array([1.0, float("nan")])
    with pytest.raises(OverflowError):
        seconds_to_nanoseconds_array([1e12])


def test_write_csv_is_the_row_by_row_text(tmp_path):
    """estimate's CSV writer: float stamps, integer stamps, and stamps past int64
    nanoseconds (row by row then), each the text written one row at a time before."""
    from ukf_orientation.commands.estimate import CSV_HEADER, write_csv
    from ukf_orientation.core.timestamps import seconds_to_nanoseconds

    rng = np.random.default_rng(2)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    xyzw = np.concatenate([q[:, 1:], q[:, :1]], axis=1)
    for ts in (1.7e9 + 0.01 * np.arange(500) + rng.uniform(0, 1e-3, 500),
               np.linspace(1e11, 1e11 + 5, 500)):
        write_csv(tmp_path / "a.csv", ts, q)
        ns = [seconds_to_nanoseconds(t) for t in ts]
        assert (tmp_path / "a.csv").read_text() == CSV_HEADER + "\n" + _plain_big(ns, xyzw)
    ns = (1_700_000_000 * 10**9 + 10**7 * np.arange(500)).tolist()
    write_csv(tmp_path / "b.csv", q_wxyz=q, ns=ns)
    assert (tmp_path / "b.csv").read_text() == CSV_HEADER + "\n" + _plain(ns, xyzw)


def _plain_big(ns, values) -> str:
    """:func:`_plain` for stamps as Python ints of any size."""
    return "".join(f"{format_nanoseconds(n)}," + ",".join(f"{v:.9f}" for v in row) + "\n"
                   for n, row in zip(ns, np.asarray(values).tolist()))
