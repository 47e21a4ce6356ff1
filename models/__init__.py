"""MJCF models and parameter presets of the SR-ARM twin (package data)."""
