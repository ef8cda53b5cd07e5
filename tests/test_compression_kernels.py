"""The streamed compression's kernels against their definitions, evaluated with numpy.

The chunk moments (:func:`xnav.joint.compression._moments`):

``S_pjm = sum_i w_i d_i^p exp(2 pi i m phi_i)`` (p <= 2, m <= M) and the p = 0 sums up to
2M: the kernel tiles the photons and runs the harmonic recursion across a tile, so the
chunks here are sized to cut tiles unevenly (empty, 1 photon, one tile exactly, a
tile plus one, several tiles) and the weights include zeros (a bootstrap's Poisson
counts). Tolerance: 1e-12 of the largest moment. The recursion z^m = z^(m-1) z loses
about m ulp per photon against exp(2 pi i m phi) evaluated afresh, and the sums are
reassociated; 1e-12 is 4000 times that at M = 16 and still fails on a wrong harmonic, a
missed photon or a tile boundary counted twice (each of which is >= 1e-4 of the largest
moment here).

The reference phase (:class:`xnav.joint.distributed.ChunkPhase`): each photon's
Chebyshev series of the chunk it falls in, against numpy's ``chebval`` per chunk. The
kernel runs the recurrence across tiles of photons in the same order of operations as
one photon at a time, so the tolerance is rounding: 1e-12 cycles for phases of ~10.

The chunk offsets (:func:`xnav.joint.compression._chunk_offsets`): the runs of equal
``floor((t - origin) / chunk_s)``, exactly, photons on cell edges included."""

import numpy as np
import pytest

from numpy.polynomial import chebyshev as C

from xnav.joint.compression import _UNIT, MOMENT_TILE, _chunk_offsets, _moments
from xnav.joint.distributed import _PHASE_TILE, ChunkPhase


def _direct(phase, d, w, off, m_max):
    nchunk = off.size - 1
    s = np.zeros((nchunk, 3, m_max), complex)
    e = np.zeros((nchunk, 2 * m_max), complex)
    m = np.arange(1, 2 * m_max + 1)
    for j in range(nchunk):
        a, b = off[j], off[j + 1]
        z = np.exp(2j * np.pi * np.outer(phase[a:b], m))          # (n, 2M)
        e[j] = (w[a:b, None] * z).sum(axis=0)
        for p in range(3):
            s[j, p] = (w[a:b, None] * d[a:b, None] ** p * z[:, :m_max]).sum(axis=0)
    return s, e


@pytest.fixture(scope="module")
def photons():
    rng = np.random.default_rng(20261224)
    sizes = [0, 1, MOMENT_TILE, MOMENT_TILE + 1, 3 * MOMENT_TILE + 17, 5, 0, 2 * MOMENT_TILE]
    off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n = int(off[-1])
    chunk = np.repeat(np.arange(len(sizes)), sizes)
    tc = 10.0 * np.arange(len(sizes)) + 5.0
    t = tc[chunk] + rng.uniform(-5.0, 5.0, n)
    # phases in cycles far from 0, as a pulsar model gives them (the kernel keeps the
    # fractional part), with a pulse so that the harmonics are not all noise
    phase = 3.0e6 + rng.normal(0.3, 0.05, n) + rng.integers(0, 1000, n)
    w = rng.poisson(1.0, n).astype(float)
    return {"t": t, "tc": tc, "off": off, "phase": phase, "w": w, "chunk": chunk}


@pytest.mark.parametrize("m_max", [1, 2, 16])
def test_unit_weights_match_the_definition(photons, m_max):
    p = photons
    d = p["t"] - p["tc"][p["chunk"]]
    s, e = _moments(p["phase"], p["t"], p["tc"], _UNIT, p["off"], m_max)
    s0, e0 = _direct(p["phase"] - np.floor(p["phase"]), d, np.ones(d.size), p["off"], m_max)
    np.testing.assert_allclose(s, s0, rtol=0, atol=1e-12 * np.abs(s0).max())
    np.testing.assert_allclose(e, e0, rtol=0, atol=1e-12 * np.abs(e0).max())
    assert np.all(s[[0, 6]] == 0) and np.all(e[[0, 6]] == 0)        # the empty chunks


@pytest.mark.parametrize("m_max", [1, 16])
def test_weights_match_the_definition(photons, m_max):
    p = photons
    d = p["t"] - p["tc"][p["chunk"]]
    frac = p["phase"] - np.floor(p["phase"])
    s, e = _moments(frac, d, np.zeros(p["off"].size - 1), p["w"], p["off"], m_max)
    s0, e0 = _direct(frac, d, p["w"], p["off"], m_max)
    np.testing.assert_allclose(s, s0, rtol=0, atol=1e-12 * np.abs(s0).max())
    np.testing.assert_allclose(e, e0, rtol=0, atol=1e-12 * np.abs(e0).max())
    # the one-photon chunk: its moments are the photon's own terms, exactly up to rounding
    i = p["off"][1]
    z = np.exp(2j * np.pi * frac[i] * np.arange(1, m_max + 1))
    np.testing.assert_allclose(s[1, 2], p["w"][i] * d[i] ** 2 * z, rtol=1e-13, atol=1e-13)


def test_chunk_phase_matches_chebval_per_chunk():
    rng = np.random.default_rng(7)
    # chunks of uneven length, one much longer than a tile's photons, one with none
    edges = np.array([0.0, 3.0, 3.5, 40.0, 41.0, 41.0 + 1e-3, 60.0])
    chunks = np.stack([edges[:-1], edges[1:]], axis=1)
    coef = rng.normal(size=(chunks.shape[0], 16)) * 10.0 ** -np.arange(16)
    coef[:, 0] += 10.0
    n_per = [7, 1, 5 * _PHASE_TILE + 3, 0, 2, _PHASE_TILE]
    t = np.concatenate([rng.uniform(a, b, k) for (a, b), k in zip(chunks, n_per)])
    t = np.sort(np.concatenate([t, chunks[[1, 2, 4], 0]]))   # photons on chunk starts
    got = ChunkPhase(chunks, coef)(t)
    j = np.searchsorted(chunks[:, 0], t, side="right") - 1
    mid, half = chunks.mean(axis=1), 0.5 * (chunks[:, 1] - chunks[:, 0])
    want = np.array([C.chebval((ti - mid[k]) / half[k], coef[k]) for ti, k in zip(t, j)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # a later block starting inside the series (as the streaming blocks do)
    np.testing.assert_allclose(ChunkPhase(chunks, coef)(t[900:]), want[900:], rtol=0, atol=1e-12)


def test_chunk_offsets_equal_the_cells_of_every_photon():
    rng = np.random.default_rng(9)
    origin, cs = 5.4e8 - 3.3, 10.0
    t = 5.4e8 + rng.uniform(0.0, 500.0, 20000)
    edges = origin + cs * np.arange(1, 50)
    t = np.sort(np.concatenate([t, edges, np.nextafter(edges, 0.0), edges[:5]]))
    ids = np.floor((t - origin) / cs).astype(np.int64)
    want = np.concatenate([[0], np.nonzero(np.diff(ids))[0] + 1, [t.size]])
    assert np.array_equal(_chunk_offsets(t, origin, cs), want)
    assert np.array_equal(_chunk_offsets(t[:1], origin, cs), [0, 1])
    assert np.array_equal(_chunk_offsets(np.zeros(0), origin, cs), [0])
