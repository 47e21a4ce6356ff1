"""experiment.References: made a block at a time, the same float64 values as the scenario
evaluated at once over the whole run, for every shipped scenario."""

from __future__ import annotations

import numpy as np
import pytest

from srarm_twin.experiments.experiment import References
from srarm_twin.core.scenarios import SCENARIOS


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_blocks_equal_the_whole_run_at_once(name):
    sc, period, n = SCENARIOS[name], 1e-3, 25_037  # n not a whole number of blocks
    whole = sc.reference(np.arange(n) * period)
    refs = References(sc, n, period)
    by_tick = np.array([refs[k] for k in range(n)])
    assert by_tick.tobytes() == whole.tobytes()
    assert np.asarray(refs).tobytes() == whole.tobytes() and refs[-1] == whole[-1]
    assert refs[1234:5678].tobytes() == whole[1234:5678].tobytes() and len(refs) == n
    with pytest.raises(IndexError, match="outside"):
        refs[n]
