"""Shared fixtures: the default pipeline (every setting at its default) on the embedded synthetic reach, built once."""

import numpy as np
import octoskill as o
import pytest


@pytest.fixture(scope="session")
def arm():
    return o.smooth(o.synthetic_reach(seed=0))


@pytest.fixture(scope="session")
def chain(arm):
    return o.decompose(arm)


@pytest.fixture(scope="session")
def model(chain):
    return o.DSGMR(random_state=0).fit(chain)


@pytest.fixture(scope="session")
def transferred(chain):
    return o.transfer(chain, random_state=0)


def pct_errors(a, b, length):
    e = np.linalg.norm(a - b, axis=-1)
    return 100 * np.sqrt((e**2).mean()) / length, 100 * e.max() / length
