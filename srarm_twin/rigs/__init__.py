"""Other rigs' recordings: which documented firmware law ran them (gkeiel; the laws: examples/rigs/),
and the synthetic rig of issue 18 whose recordings the twin makes (synthetic)."""
