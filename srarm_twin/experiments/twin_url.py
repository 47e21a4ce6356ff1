"""What a `twin://` DAQ URL opens (here, above the plant: the mystery bench draws on validate's spreads).

  daq = open_daq("twin://lab-arm?rate=500")      # registered when srarm_twin is imported
"""

from __future__ import annotations

from hardware import DAQError, ParsedURL, register_daq_scheme

from srarm_twin.experiments.mystery import open_mystery_daq
from srarm_twin.plant.daq import TwinDAQ, open_twin_daq


def _from_url(url: ParsedURL) -> TwinDAQ:
    """twin://PRESET[?rate=HZ], twin:///path/params.toml, or twin://mystery[?seed=N] (a bench of
    undisclosed parameters: `srarm_twin.experiments.mystery`); the rate defaults to 1 kHz."""
    rate = url.number("rate", 1000.0)
    if not rate > 0:
        raise DAQError(f"{url.text!r}: option rate must be > 0 Hz, got {rate!r}")
    if url.target == "mystery":
        seed = url.number("seed", 0, integer=True)
        if seed < 0:
            raise DAQError(f"{url.text!r}: option seed must be a whole number >= 0, got {seed!r}")
        return open_mystery_daq(seed, 1.0 / rate)
    return open_twin_daq(url.target or "lab-arm", 1.0 / rate)


register_daq_scheme("twin", _from_url)
