"""Parameter presets (TOML), listed by ``srarm-twin presets``."""
