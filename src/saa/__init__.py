"""saa: real-time vision-based sense-and-avoid for unmanned aircraft.

The flight core (camera, stabilise, enhance, tbd, detect, track, assess, avoid,
pipeline) never imports the simulator (``saa.sim``), evaluation (``saa.eval``),
reporting (``saa.report``) or the command line (``saa.cli``).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
