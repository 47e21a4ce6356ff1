"""The chunk encoder's fixed-width JSON payloads read back (json) as exactly the numbers logged;
its two ways of laying out a chunk's records (one numpy array, or message by message) write the
same bytes; a number that outgrows its field falls back to one by one."""

from __future__ import annotations

import json

import numpy as np

from srarm_twin.logs import logwriter

TEMPLATE = (b'{"timestamp":{"sec":%-10d,"nsec":%-9d},"rotation":{"y":%-24.17g,"w":%-24.17g},'
            b'"weights":[%-24.17g,%-24.17g]}')


def values(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    v = np.column_stack([np.arange(n) // 1000, (np.arange(n) % 1000) * 1_000_000, rng.normal(size=n),
                         rng.normal(size=n) * 1e-300, rng.uniform(-1e6, 1e6, n), rng.normal(size=n)])
    v[3, 2], v[4, 3], v[5, 4] = np.nan, np.inf, -0.0
    return v


def test_payloads_read_back_as_the_numbers():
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


def test_the_array_and_message_by_message_layouts_write_the_same_chunk():
    """The (n, row) array of fixed-width records against struct-packed records one message at a
    time (what a block of ready payloads, template None, takes), for the same payloads."""
    v = values(1000)
    data, size = logwriter.format_block(TEMPLATE, v)
    ready = [data[k * size:(k + 1) * size] for k in range(1000)]
    common = {"log_times": np.arange(1000) * 1_000_000, "sequence": np.arange(1000),
              "last": [(3, 999_000_000, b'{"tick":999}')]}
    volts = (1, b'{"volts":%-24.17g}', v[:, 2:3])
    (ra, ia, *ta), (rb, ib, *tb) = (logwriter.encode_chunk({**common, "blocks": [volts, block]})
                                    for block in [(2, TEMPLATE, v), (2, None, ready)])
    assert ra == rb and ta == tb
    assert ia.keys() == ib.keys() and all(np.array_equal(a, b) for c in ia for a, b in zip(ia[c], ib[c]))


def test_a_number_longer_than_its_field_is_formatted_one_by_one():
    v = np.array([[1.0], [12345678901.0], [3.0]])  # 11 digits in a 9-wide integer field
    out = logwriter.format_block(b'{"n":%-9d}', v)
    assert out == [b'{"n":1        }', b'{"n":12345678901}', b'{"n":3        }']
