"""Behaviour unchanged: every profile's first 500 lockstep transitions of seed 1, and the
weights after them, hash exactly as tests/golden/lockstep-seed1.json recorded them before the
restructuring (tests/golden/make.py)."""

from __future__ import annotations

import json

import pytest

from tests.golden.make import GOLDEN, PROFILES, STEPS, hashes

EXPECTED = json.loads(GOLDEN.read_text())


def test_every_profile_has_a_golden_entry():
    assert sorted(EXPECTED) == sorted(p.stem for p in PROFILES.glob("*.toml"))


@pytest.mark.parametrize("profile", sorted(EXPECTED))
def test_lockstep_behaviour_matches_the_golden_hashes(profile):
    got = hashes(profile)
    assert got["n"] == STEPS
    assert got == EXPECTED[profile]
