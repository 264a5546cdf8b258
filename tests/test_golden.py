"""Pinned results: what a published campaign means must not change by accident.

Each golden task is one realization of the seed derivation (`SeedSequence([2002, L, r])`), the
threshold transform and the simulator: its seed, the bits of sigma_c, the avalanche count, m2
and a checksum of the broken map are stored here, and so are the row checksums of the campaign
format. A change to any of them changes every number of docs/REPRODUCTION.md and the meaning of
every user's resumed campaign: if it is deliberate, update these values in the same commit and
say so in the changelog of docs/FORMAT.md ("Changes that alter results").

The direct method is pinned to the bit on x86-64 machines with FMA and the same glibc (its
thresholds and kernel come from the C library's log1p and pow on every CPU, sim/libm.py; until
docs/FORMAT.md's change of 2026-12-17 numpy's, which took Intel's SVML on CPUs with AVX-512 and
gave the values these replace there). The fast method's FFT rounding depends on the ducc0
and scipy builds, so its sigma_c is pinned to 1e-12 relative, its avalanche sequence (count,
m2, broken map) exactly.
"""
import hashlib

import numpy as np
import pytest

import sim
from campaign.store import IDENTITY_DTYPE, Layout, encode
from campaign.tasks import task_seed, task_seeds

# (L, gamma, realization, method, seed, sigma_c.hex(), n_avalanches, m2, blake2b-64 of broken)
GOLDEN = [
    (9, 0.0, 0, "direct", 1350631901345998395, "0x1.d817535738365p-2", 16, 46, "7155f2670d777d18"),
    (17, 2.2, 1, "direct", 3852653252720033027, "0x1.bb8fc8fbc2033p-2", 67, 2260, "1dde37d2176ca938"),
    (33, 9.0, 2, "direct", 15844368268327807713, "0x1.6352c34fda196p-2", 121, 458, "dc20a42f03a658dd"),
    (33, 3.0, 4, "direct", 8380567933072568300, "0x1.a2d9f8e094c0bp-2", 201, 8635, "93f8dd7250ff1e29"),
    (65, 2.2, 0, "direct", 3911997405563050699, "0x1.b2da10f23e8a1p-2", 853, 23014, "b3dc700eff605ca6"),
    (65, 2.2, 0, "fast", 3911997405563050699, "0x1.b2da10f23e8b5p-2", 853, 23014, "b3dc700eff605ca6"),
    (129, 1.0, 3, "fast", 12369853656621844874, "0x1.b8eabfeccf52fp-2", 3563, 60190, "d84c97abcb9beff7"),
    (97, 9.0, 1, "fast", 10064137348932737971, "0x1.36fdf954faeb6p-2", 919, 2901, "153a45c0edf31475"),
]


def _map_digest(broken):
    return hashlib.blake2b(np.ascontiguousarray(broken).tobytes(), digest_size=8).hexdigest()


@pytest.mark.parametrize("L, gamma, r, method, seed, sigma_hex, n_aval, m2, digest", GOLDEN)
def test_golden_realization(L, gamma, r, method, seed, sigma_hex, n_aval, m2, digest):
    assert task_seed(2002, L, r) == seed
    assert int(task_seeds(2002, [L], [r])[0]) == seed
    real = sim.simulate(L, gamma, seed=seed, method=method)
    assert real.method == method
    assert (real.n_avalanches, real.m2, _map_digest(real.broken)) == (n_aval, m2, digest)
    if method == "direct":
        assert real.sigma_c.hex() == sigma_hex
    else:
        assert real.sigma_c == pytest.approx(float.fromhex(sigma_hex), rel=1e-12, abs=0)


def test_golden_seeds_of_the_derivation():
    assert task_seed(2002, 65, 3) == 11625736534779661521
    assert task_seed(0, 2, 0) == 17195319236771816063
    assert task_seed(2**63 - 1, 16385, 10**7 - 1) == 13359059098231579487


@pytest.mark.parametrize("L, gamma, r, maps, want", [(17, 2.2, 1, 1, b"cfae8df64f38ecd9"),
                                                     (33, 9.0, 2, 0, b"8660a0458385063f")])
def test_golden_row_checksums(L, gamma, r, maps, want):
    """The checksum of a finished row: its fields, histograms, stress and map, as stored."""
    row = np.zeros(1, IDENTITY_DTYPE)[0]
    row["id"], row["gamma"], row["L"], row["realization"] = f"L{L}-g{gamma!r}-r{r}", gamma, L, r
    row["seed"], row["lrow"], row["map_row"] = task_seed(2002, L, r), r, 0 if maps else -1
    real = sim.simulate(L, gamma, seed=int(row["seed"]), method="direct")
    out, _ = encode(row, real, Layout(maps, True))
    assert out["checksum"] == want
