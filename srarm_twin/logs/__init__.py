"""Run logs: MCAP writing and reading, summaries, plots, CSV export, Foxglove schemas, output folders."""
