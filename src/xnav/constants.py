"""Physical constants, each named with its unit and its source.

SI units throughout. Where a value belongs to a model (a gravity field's GM, an
ephemeris's GM_sun) the model's own value is read from its file; the values here are
the conventional ones used where no model says otherwise.
"""

C_M_S = 299_792_458.0  # speed of light, exact (SI)
AU_M = 149_597_870_700.0  # astronomical unit, exact (IAU 2012 B2)
DAY_S = 86_400.0
JULIAN_YEAR_S = 365.25 * DAY_S
MJD_TO_JD = 2_400_000.5

# Gravitational parameters
GM_EARTH_M3_S2 = 3.986004415e14  # EIGEN-6S / EGM2008 / IERS 2010 (TT-compatible)
GM_SUN_M3_S2 = 1.32712440041e20  # IAU 2015 nominal / DE421 (TDB-compatible)
GM_MOON_M3_S2 = 4.902800066e12  # DE421 (GM_earth / 81.30056907...)

# Earth shape
R_EARTH_EQ_M = 6_378_137.0  # WGS84 equatorial radius
F_EARTH_WGS84 = 1.0 / 298.257223563  # WGS84 flattening
OMEGA_EARTH_RAD_S = 7.292115e-5  # mean Earth rotation rate (IERS 2010)

# Sun
R_SUN_M = 6.957e8  # nominal solar radius (IAU 2015 B3)
SOLAR_PRESSURE_1AU_N_M2 = 4.56e-6  # 1361 W/m^2 / c (total solar irradiance / c)
R_MOON_M = 1.7374e6  # mean lunar radius

# Relativistic time scales (IAU 2006 B3, IAU 2000 B1.9)
L_B = 1.550519768e-8  # TCB -> TDB rate
L_G = 6.969290134e-10  # TCG -> TT rate
TDB0_S = -6.55e-5  # TDB - TCB offset at T0
T0_MJD = 43144.0003725  # 1977-01-01T00:00:32.184 TT, where TT = TCG = TCB

# Offsets between atomic scales
TT_MINUS_TAI_S = 32.184
TAI_MINUS_GPS_S = 19.0

# Solar Shapiro delay prefactor 2 GM_sun / c^3 (s)
SHAPIRO_SUN_S = 2.0 * GM_SUN_M3_S2 / C_M_S**3
