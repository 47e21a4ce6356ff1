"""The twin against recordings: replay, rerun, compare, calibrate, campaigns."""
