"""Bad clouds never raise through the online answer: grasps or a failure from its set.

The recipes of :mod:`tests.planner.test_bad_clouds` go through
:func:`server.online.transfer_from_cloud` on a store with templates, and the
negative-bin cloud (points below the 0.5th percentile along the object's axis,
which made ``np.bincount`` raise and REST answer 422 with numpy's message)
through the function and through ``POST /api/v1/transfer``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import event, given

from db import open_store
from server import online
from tests.planner.test_bad_clouds import PROPERTY, RECIPES, _tail, base_clouds, make_cloud
from tests.planner.test_matching import EYE
from tests.server.apiutil import cloud_request
from tests.server.test_online import _fill

UP = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def bases():
    return base_clouds()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    s = open_store(tmp_path_factory.mktemp("bad_clouds"))
    _fill(s)
    yield s
    s.close()


def _answered(res: online.OnlineResult) -> None:
    """A failure from the documented set and no grasp, or grasps and no failure."""
    if res.failure:
        assert res.failure in online.FAILURES and res.message and res.chosen == -1
    else:
        assert res.grasps


@PROPERTY
@given(recipe=RECIPES)
def test_any_cloud_gets_grasps_or_a_documented_failure(store, bases, recipe):
    res = online.transfer_from_cloud(store, make_cloud(recipe, bases), category="hammer",
                                     viewpoint=EYE, up=UP, check=False)
    event(f"{recipe[0]}: {res.failure or 'grasps'}")
    _answered(res)


def _negative_bin_cloud(bases) -> np.ndarray:
    return np.concatenate([bases["hammer"], _tail(bases["hammer"], 7)])


def test_the_negative_bin_cloud_gets_an_answer(store, bases):
    res = online.transfer_from_cloud(store, _negative_bin_cloud(bases), category="hammer",
                                     task="use", viewpoint=EYE, up=UP)
    _answered(res)
    assert res.match is not None  # it is a hammer: matched, not refused


def test_the_negative_bin_cloud_gets_an_answer_over_rest(api, bases):
    _fill(api.store, n=3)
    # under the test's 200 kB body limit: the object, the tail and a tenth of the table
    r = api.post("/api/v1/transfer", json=cloud_request(_negative_bin_cloud(bases), EYE))
    assert r.status_code == 200, r.text
    out = r.json()
    if out["failure"] is None:
        assert out["grasps"] and out["chosen"] >= 1
    else:
        assert out["failure"] in online.FAILURES and out["chosen"] is None
    assert {p["part"] for p in out["parts"]} == {"head", "handle"}
