"""Shared fixtures. The checkout these tests live in comes first on sys.path, so they test its code
even where another copy of lexmpc is installed."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np
import pytest

from lexmpc import load_problem


@pytest.fixture
def rng():
    """A fresh seeded generator for every test (results do not depend on test order)."""
    return np.random.default_rng(20240607)


@pytest.fixture(scope="session")
def problem():
    """The paper's case study with default parameters (do not mutate)."""
    return load_problem("cart-arm")


@pytest.fixture(scope="session")
def arm(problem):
    return problem.system

