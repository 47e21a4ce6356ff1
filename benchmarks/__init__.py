"""`srarm-twin bench`: the project's speed as ratios against baselines measured beside it."""
