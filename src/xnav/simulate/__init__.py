"""The observation simulator behind ``xnav simulate`` (issue 4).

Modules (nothing is imported here, so ``import xnav.simulate`` costs nothing):

* :mod:`~xnav.simulate.templates` -- pulse-profile library, duty cycle, widening;
* :mod:`~xnav.simulate.instruments` -- Insight-HXMT LE/ME/HE presets, TOML instruments;
* :mod:`~xnav.simulate.geometry` -- occultation, elevation, SAA: good time intervals;
* :mod:`~xnav.simulate.photons` -- background and pulsed photons in spacecraft TT,
  exact inversion of the barycentric correction, noise, clock, chunked generation;
* :mod:`~xnav.simulate.fitsstream` -- streaming FITS binary-table writer;
* :mod:`~xnav.simulate.scenario` -- every setting of a run, TOML in, files out;
* :mod:`~xnav.simulate.analysis` -- folding a photon stream with several orbits.
"""
