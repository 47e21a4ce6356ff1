"""Other rigs' recordings: which documented firmware law ran them (the laws: examples/rigs/)."""
