"""sinterflow: DEM sintering of polymer particle pairs on LIGGGHTS."""

__version__ = "0.1.0"
