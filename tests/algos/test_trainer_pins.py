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
# The heuristics give the same bits on both families, and so did the Q learners' numerics 1;
# their numerics 2 (a fastmath acting kernel) is pinned for the family it was computed on.
EXACT = {
    "iql": {AMD: "e51266ddb68c450d74d31ef1eeb8acf53b3121f9cb93d9804430e7adf07af5b5"},
    "mappo": {
        INTEL: "99b31d2a723a0d018c06c015eee44e80a6fac802ad727b08f56e6db8936134aa",
        AMD: "aa87a29f4e2b35531d67282d39dcbb09d42464f439e3bfad7dc4f9b493927c6c",
    },
    "maven": {AMD: "c75b644b2f58c12fed541dd26b4e9e5bc2578bc78f39bdcc8977da987bc8db0c"},
    "qmix": {AMD: "be8125a40207610127d578417f11660e6ae27cd5160084e9b0d4bbad414a1a3a"},
    "qtran": {AMD: "251367d90caf53ed24702a3ddc5f9c60e12c8167ab506aa6af2323e75f7e1aba"},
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
    "iql": "996471589ed4f1eefa4a1dac3ec81689c286e5f8b02bb74e0e1d6f8f2cf96738",
    "mappo": "b2edaf3559e78877681e62b16ac4f5b8407a8c27a97c8e60977842cc809a928c",
    "maven": "0350fc0d7677308012b404291222af55d7b978f360a3ba852fb56f956953152e",
    "qmix": "e7a756e14194a3627fe03e546286c2bb0a76f19b0c40fb15295d096b5921f368",
    "qtran": "4d9eef87f0f9c6e87a705f69d6bd06a096609a6c02fa1b8ef47a368b34cab52c",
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
