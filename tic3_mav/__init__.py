"""tic3-mav: cooperative area-coverage planning for heterogeneous unmanned fleets, exported as MAVLink missions."""

__version__ = "0.1.0"
