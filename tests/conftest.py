"""Shared fixtures: the default pipeline on the embedded synthetic reach, built once."""

import numpy as np
import octoskill as o
import pytest
from octoskill.pipeline import DEFAULTS


@pytest.fixture(scope="session")
def arm():
    return o.smooth(o.synthetic_reach(seed=0), DEFAULTS["n_s"], DEFAULTS["n_t"], DEFAULTS["degree"])


@pytest.fixture(scope="session")
def chain(arm):
    return o.decompose(arm)


@pytest.fixture(scope="session")
def model(chain):
    return o.DSGMR(DEFAULTS["n_components"], kp=DEFAULTS["kp"], random_state=0).fit(chain)


@pytest.fixture(scope="session")
def transferred(chain):
    return o.transfer(chain, o.StiffFlop(), method=DEFAULTS["transfer_method"],
                      n_components=DEFAULTS["robot_components"], kp=DEFAULTS["robot_kp"],
                      gamma=DEFAULTS["gamma"], random_state=0)


def pct_errors(a, b, length):
    e = np.linalg.norm(a - b, axis=-1)
    return 100 * np.sqrt((e**2).mean()) / length, 100 * e.max() / length
