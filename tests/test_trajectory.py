"""Trajectory interpolation and coverage checks on an analytic circular orbit."""

import numpy as np
import pytest

from xnav.errors import XnavError
from xnav.trajectory import Trajectory

MU = 3.986004415e14
A = 6.9e6
W = np.sqrt(MU / A**3)


def circular(t):
    r = A * np.stack([np.cos(W * t), np.sin(W * t), np.zeros_like(t)], axis=-1)
    v = A * W * np.stack([-np.sin(W * t), np.cos(W * t), np.zeros_like(t)], axis=-1)
    return r, v


def test_hermite_error_within_bound():
    t = np.arange(0, 6000.0, 60.0)
    r, v = circular(t)
    traj = Trajectory(58000, t, r, v)
    tq = np.linspace(0, t[-1], 7777)
    rq, vq = traj.interpolate(tq)
    rt, vt = circular(tq)
    bound = 60.0**4 * W**4 * A / 384  # the module docstring's bound, m
    err = np.linalg.norm(rq - rt, axis=1).max()
    assert err < bound and err > bound / 20  # the bound is tight, not vacuous
    assert np.linalg.norm(vq - vt, axis=1).max() < 0.05  # m/s


def test_coverage_and_gaps():
    t = np.concatenate([np.arange(0, 600.0, 60.0), np.arange(3000.0, 3600.0, 60.0)])
    r, v = circular(t)
    traj = Trajectory(58000, t, r, v, source="orbit.fits")
    traj.check_coverage(np.array([10.0, 3100.0]))
    with pytest.raises(XnavError, match="covers only"):
        traj.check_coverage(np.array([-5.0]))
    with pytest.raises(XnavError, match="gap"):
        traj.check_coverage(np.array([1000.0]))
    with pytest.raises(XnavError, match="covers only"):
        traj.interpolate(np.array([4000.0]))
    # rebasing: the same instant expressed from another day
    traj.check_coverage(np.array([86400.0 + 10.0]), mjdref=57999)


def test_invalid_samples():
    with pytest.raises(XnavError, match="NaN"):
        Trajectory(0, [0.0, 1.0], [[np.nan, 0, 0], [1, 0, 0]], [[0, 0, 0], [0, 0, 0]])
    with pytest.raises(XnavError, match="at least two"):
        Trajectory(0, [0.0], [[1, 0, 0]], [[0, 0, 0]])
