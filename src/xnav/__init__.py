"""xnav: X-ray pulsar navigation.

Determine a spacecraft's orbit from the arrival times of X-ray photons from pulsars
(the SEPO method of Zheng et al. 2019, Insight-HXMT), with the timing chain, orbit
dynamics, observation simulator and estimators it stands on.

SI units inside (m, m/s, s, rad); conversions happen at the edges (files, CLI, reports).
"""

__version__ = "0.1.0"

from xnav.errors import XnavError  # noqa: E402,F401
