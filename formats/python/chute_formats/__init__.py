"""Python readers of chute's files.

- `chute_formats.trajectory`: the MCAP trajectory files of chute-sim (numpy and the `mcap`
  package only); its `read(path)` is also importable from here.
- `chute_formats.cg`: chute-cg's output folders as pandas DataFrames with units
  (`load_profiles`, `load_orientation`, `load_history`, `load_metadata`, `load_regime`).
  Imported on its own (`import chute_formats.cg`) so that reading trajectories needs no
  pandas.
"""

from .trajectory import read

__version__ = "0.1.0"
__all__ = ["read", "__version__"]
