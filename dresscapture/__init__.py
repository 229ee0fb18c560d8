"""dresscapture: bimanual robot-assisted dressing for two Franka Research 3 arms.

The package is the Qt-free core: geometry of the spherical dressing frame, the GMM/GMR policy,
the dressing-effectiveness metric, the MCAP session store, the robot backends (the MuJoCo twin
and the real FR3 pair) and the recording and replay loops. The desktop app lives in ``ui``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dresscapture")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
