"""Pinned results of one small population per trainer family (tests/pins.py).

The exact hashes were computed by the code before the trainers shared one base class, on the
CPU families named: a change of one means that family's numbers changed. The outcome hashes
hold on every CPU (tests/algos/test_cpu_emulation.py runs them under emulated ones).
"""

from __future__ import annotations

import pytest

from tests.pins import CASES, check_exact, digests, population

INTEL = "GenuineIntel AVX512"
AMD = "AuthenticAMD AVX2"
# The Q learners, the heuristics and IQL's game give the same bits on both families.
EXACT = {
    "iql": dict.fromkeys(
        (INTEL, AMD), "450ede3a069bdbc3f68564967f2af54de90d3518a8f0424e881da421d212358a"
    ),
    "mappo": {
        INTEL: "99b31d2a723a0d018c06c015eee44e80a6fac802ad727b08f56e6db8936134aa",
        AMD: "aa87a29f4e2b35531d67282d39dcbb09d42464f439e3bfad7dc4f9b493927c6c",
    },
    "maven": dict.fromkeys(
        (INTEL, AMD), "f5aa56bd24ca2615ad15810ba94608d48098719a54bf02d734a817bab3cdefa4"
    ),
    "qmix": dict.fromkeys(
        (INTEL, AMD), "fdc7e8e55a7627df8e2d941c0ad9a6f486658e20fb5b756051056efb2198f534"
    ),
    "qtran": dict.fromkeys(
        (INTEL, AMD), "fc9e13cb9fef9302b0e2755c36e1ba0e3f6ad14ce606060d0473da1958c001d8"
    ),
    "random": dict.fromkeys(
        (INTEL, AMD), "d1189d64c3d462c2d02f63b6d761e524c7dfd1071219eacf69a3ce758e5ef0b2"
    ),
    "reinforce-ap": {
        INTEL: "cf25978dff302833cd6cd62cf8cdee2700e04f612d9b8f2c05f7c6f990b444ad",
        AMD: "f4c6429b840db1e0bd6fd30c220c47ee2c53d17972cf5a0d13fb445581f4a059",
    },
    "sweep-cover": dict.fromkeys(
        (INTEL, AMD), "578ac586e378a9f85b654f0d64959b9c64cfabbf870b172937d60e2ef0d4a3f0"
    ),
}
OUTCOMES = {
    "iql": "a8e8c0ac92f4812bf10615f5d2c721f64fdbc8d52faa62928e7304420bec8fd1",
    "mappo": "b2edaf3559e78877681e62b16ac4f5b8407a8c27a97c8e60977842cc809a928c",
    "maven": "f59fe93be77fa6e20ea7cf9b3fcb95c655f9d8a7170ae50d4c5b7bfac1514249",
    "qmix": "45018f886614a040e89178375352723b6a82fac07e66218a56854fec3438d4ca",
    "qtran": "1f86ab073a40e0851c189fd1fabc8c965e4cd733920793b14ec00a231e3a26d3",
    "random": "d1189d64c3d462c2d02f63b6d761e524c7dfd1071219eacf69a3ce758e5ef0b2",
    "reinforce-ap": "05c006662f9d676d3131566307899bc186b6bf03dce44146b417c528829d8b6b",
    "sweep-cover": "578ac586e378a9f85b654f0d64959b9c64cfabbf870b172937d60e2ef0d4a3f0",
}


@pytest.fixture(scope="module")
def trained():
    return {}


def _digests(trained, algo):
    if algo not in trained:
        trained[algo] = digests(algo, population(algo))
    return trained[algo]


def test_every_case_is_pinned():
    assert sorted(EXACT) == sorted(OUTCOMES) == sorted(CASES)


@pytest.mark.parametrize("algo", sorted(CASES))
def test_outcomes_are_pinned_for_every_cpu(trained, algo):
    assert _digests(trained, algo)["outcomes"] == OUTCOMES[algo]


@pytest.mark.parametrize("algo", sorted(CASES))
def test_same_seed_same_bits_when_trained_again(trained, algo):
    assert digests(algo, population(algo)) == _digests(trained, algo)


@pytest.mark.parametrize("algo", sorted(CASES))
def test_exact_bits_are_pinned_per_cpu_family(trained, algo):
    check_exact(EXACT[algo], _digests(trained, algo)["exact"])
