"""Videos and key frames of runs: the scene, overlays, encoding, frames into MCAP."""
