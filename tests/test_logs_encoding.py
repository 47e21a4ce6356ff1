"""The chunk encoder's two ways of filling fixed-width JSON templates (numba's compiled
`fill_field`, or the %-template) write the same bytes, and every payload reads back (json)
as exactly the numbers logged; a number that outgrows its field falls back to one by one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from srarm_twin.logs import logwriter

pytest.importorskip("numba")

TEMPLATE = (b'{"timestamp":{"sec":%-10d,"nsec":%-9d},"rotation":{"y":%-24.17g,"w":%-24.17g},'
            b'"weights":[%-24.17g,%-24.17g]}')


@pytest.fixture(params=["compiled", "template"])
def fill(request, monkeypatch):
    compiled = logwriter._compiled_fill(load=True)
    monkeypatch.setattr(logwriter, "_FILL", [compiled if request.param == "compiled" else None])
    return request.param


def values(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    v = np.column_stack([np.arange(n) // 1000, (np.arange(n) % 1000) * 1_000_000, rng.normal(size=n),
                         rng.normal(size=n) * 1e-300, rng.uniform(-1e6, 1e6, n), rng.normal(size=n)])
    v[3, 2], v[4, 3], v[5, 4] = np.nan, np.inf, -0.0
    return v


def test_payloads_read_back_as_the_numbers(fill):
    v = values(400)
    data, size = logwriter.format_block(TEMPLATE, v)
    assert len(data) == 400 * size
    for k in range(400):
        msg = json.loads(data[k * size:(k + 1) * size])
        got = [msg["timestamp"]["sec"], msg["timestamp"]["nsec"], msg["rotation"]["y"], msg["rotation"]["w"],
               *msg["weights"]]
        want = [int(v[k, 0]), int(v[k, 1])] + [None if not np.isfinite(x) else float(x) for x in v[k, 2:]]
        assert got == want
        assert repr(got[4]) == repr(float(v[k, 4]))  # -0.0 keeps its sign


def test_compiled_and_template_fills_write_the_same_chunk(monkeypatch):
    compiled = logwriter._compiled_fill(load=True)
    v = values(1000)
    batch = {"log_times": np.arange(1000) * 1_000_000, "sequence": np.arange(1000),
             "blocks": [(1, b'{"volts":%-24.17g}', v[:, 2:3]), (2, TEMPLATE, v)],
             "last": [(3, 999_000_000, b'{"tick":999}')]}
    encoded = []
    for way in (compiled, None):
        monkeypatch.setattr(logwriter, "_FILL", [way])
        encoded.append(logwriter.encode_chunk(batch))
    (ra, ia, *ta), (rb, ib, *tb) = encoded
    assert ra == rb and ta == tb
    assert ia.keys() == ib.keys() and all(np.array_equal(a, b) for c in ia for a, b in zip(ia[c], ib[c]))


def test_a_number_longer_than_its_field_is_formatted_one_by_one(fill):
    v = np.array([[1.0], [12345678901.0], [3.0]])  # 11 digits in a 9-wide integer field
    out = logwriter.format_block(b'{"n":%-9d}', v)
    assert out == [b'{"n":1        }', b'{"n":12345678901}', b'{"n":3        }']
