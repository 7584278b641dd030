"""Job parameters (``server.templates`` ``check_params``): defaults, and one clear error per
bad input that names the parameter and the value, before anything is stored."""

from __future__ import annotations

import math

import pytest

from db.store import open_store
from planner.templates import OPT
from server import cli, jobs
from server.limits import (
    MAX_BOUND_M,
    MAX_EVALUATIONS,
    MAX_GRASPS_PER_INSTANCE,
    MAX_OPT_INSTANCES,
    MAX_PER_PART,
    MAX_SEED,
)
from server.templates import JOB_KINDS, ParamsError


def test_defaults_are_filled_in():
    assert JOB_KINDS["templates_build"].check_params({"category": "mug", "per_part": 3}) == {
        "hand": "panda", "per_part": 3, "optimize": False, "seed": 0, "labels": "ground-truth",
        "maxeval": OPT.maxeval, "bound": OPT.bound, "category": "mug"}
    pool = {"hand": "panda", "seed": 0, "labels": "ground-truth", "grasps_per_instance": 2,
            "top_fraction": 0.05, "opt_instances": 6, "maxeval": 16, "bound": 0.01,
            "physics": False}
    assert JOB_KINDS["evaluate"].check_params({"category": "all"}) == {**pool, "category": "all"}
    assert JOB_KINDS["weights_fit"].check_params({}) == {**pool, "category": "all"}


@pytest.mark.parametrize("kind, params", [
    ("templates_build", {"category": "hammer", "per_part": MAX_PER_PART, "seed": MAX_SEED,
                         "optimize": True, "maxeval": MAX_EVALUATIONS, "bound": MAX_BOUND_M}),
    ("evaluate", {"category": "all", "grasps_per_instance": MAX_GRASPS_PER_INSTANCE,
                  "opt_instances": MAX_OPT_INSTANCES, "maxeval": MAX_EVALUATIONS}),
    ("evaluate", {"category": "mug", "top_fraction": 1, "grasps_per_instance": 1,
                  "labels": "stored", "physics": True, "bound": 0.02}),
    ("weights_fit", {"category": "hammer", "opt_instances": 1, "top_fraction": 1e-3}),
])
def test_edge_values_are_accepted(kind, params):
    checked = JOB_KINDS[kind].check_params(params)
    assert {k: checked[k] for k in params} == params


BAD = [
    # (kind, params, words of the message: the parameter and the value given)
    ("templates_build", {}, "templates_build needs a category"),
    ("templates_build", {"category": "chair"}, "unknown category 'chair' (known: "),
    ("templates_build", {"category": 3}, "category must be a category name, got 3"),
    ("templates_build", {"category": ["mug"]}, "category must be a category name, got ['mug']"),
    ("templates_build", {"category": "all"}, "unknown category 'all'"),
    ("templates_build", {"category": "mug", "per_part": 0}, "per_part must be a whole number "
                                                            "from 1 to 200, got 0"),
    ("templates_build", {"category": "mug", "per_part": 201}, "from 1 to 200, got 201"),
    ("templates_build", {"category": "mug", "per_part": 10_000}, "got 10000"),
    ("templates_build", {"category": "mug", "per_part": list(range(10**6))},
     "per_part must be a whole number from 1 to 200, got [0, 1, 2, 3, 4, 5, ...]"),
    ("templates_build", {"category": "mug", "maxeval": 501}, "maxeval must be a whole number "
                                                             "from 1 to 500, got 501"),
    ("templates_build", {"category": "mug", "bound": 0.2}, "at most 0.1, got 0.2"),
    ("templates_build", {"category": "mug", "per_part": [1]}, "per_part must be a whole number"),
    ("templates_build", {"category": "mug", "per_part": "3"}, "per_part must be a whole number"),
    ("templates_build", {"category": "mug", "per_part": 2.5}, "per_part must be a whole number"),
    ("templates_build", {"category": "mug", "per_part": True}, "got True"),
    ("templates_build", {"category": "mug", "per_part": None}, "got None"),
    ("templates_build", {"category": "mug", "optimize": "no"}, "optimize must be true or false, "
                                                               "got 'no'"),
    ("templates_build", {"category": "mug", "optimize": 1}, "optimize must be true or false"),
    ("templates_build", {"category": "mug", "seed": -1}, "seed must be a whole number from 0"),
    ("templates_build", {"category": "mug", "seed": 2**63}, "seed must be a whole number"),
    ("templates_build", {"category": "mug", "seed": 1.5}, "seed must be a whole number"),
    ("templates_build", {"category": "mug", "labels": "tutor"}, "labels must be one of "
                                                                "('ground-truth', 'stored'), "
                                                                "got 'tutor'"),
    ("templates_build", {"category": "mug", "labels": ["stored"]}, "got ['stored']"),
    ("templates_build", {"category": "mug", "hand": 7}, "hand must be a name, got 7"),
    ("templates_build", {"category": "mug", "hand": ""}, "hand must be a name, got ''"),
    # the API's name rule (planner.categories.check_name), as for every other name
    ("templates_build", {"category": "mug", "hand": "pan da"},
     "hand must be a name, got 'pan da' (the hand name may hold only letters, digits"),
    ("templates_build", {"category": "mug", "hand": "x" * 200_000},
     "(the hand name is 200000 characters long; at most 64 are allowed)"),
    ("evaluate", {"category": "x" * 200_000}, "category must be a name, got 'xxxxxxxxxxxx"),
    ("templates_build", {"category": "mug", "maxeval": 0}, "maxeval must be a whole number"),
    ("templates_build", {"category": "mug", "bound": 0}, "bound must be a length > 0 in metres"),
    ("templates_build", {"category": "mug", "bound": math.nan}, "got nan"),
    ("templates_build", {"category": "mug", "bound": math.inf}, "got inf"),
    ("templates_build", {"category": "mug", "bound": "0.01"}, "got '0.01'"),
    ("templates_build", {"category": "mug", "per_parts": 3},
     "unknown templates_build parameter 'per_parts' (known: category, hand, seed, labels, "
     "per_part"),
    ("templates_build", {"category": "mug", 1: 2}, "unknown templates_build parameter 1"),
    ("templates_build", [("category", "mug")], "templates_build params must be a mapping of "
                                               "names to values, got list"),
    ("evaluate", {}, "evaluate needs a category (or 'all')"),
    ("evaluate", {"category": None}, "category must be a category name, got None"),
    ("evaluate", {"category": "teapot"}, "unknown category 'teapot'"),
    ("evaluate", {"category": "mug", "top_fraction": 2}, "top_fraction must be a number in "
                                                         "(0, 1], got 2"),
    ("evaluate", {"category": "mug", "top_fraction": 0}, "top_fraction must be a number"),
    ("evaluate", {"category": "mug", "top_fraction": "0.1"}, "got '0.1'"),
    ("evaluate", {"category": "mug", "top_fraction": None}, "got None"),
    ("evaluate", {"category": "mug", "grasps_per_instance": 0}, "grasps_per_instance must be a "
                                                                "whole number from 1"),
    ("evaluate", {"category": "mug", "physics": "yes"}, "physics must be true or false, "
                                                        "got 'yes'"),
    ("evaluate", {"category": "mug", "per_part": 3}, "unknown evaluate parameter 'per_part'"),
    ("evaluate", "mug", "evaluate params must be a mapping of names to values, got str"),
    ("weights_fit", {"category": "teapot"}, "unknown category 'teapot'"),
    ("weights_fit", {"labels": None}, "labels must be one of"),
    ("weights_fit", {"opt_instances": -1}, "opt_instances must be a whole number from 1 to "
                                           "100, got -1"),
    ("evaluate", {"category": "mug", "grasps_per_instance": 51}, "from 1 to 50, got 51"),
    ("evaluate", {"category": "mug", "opt_instances": 101}, "from 1 to 100, got 101"),
    ("weights_fit", {"grasps_per_instance": "2"}, "grasps_per_instance must be a whole number"),
    ("weights_fit", None, "weights_fit params must be a mapping of names to values, got NoneType"),
]


@pytest.mark.parametrize("kind, params, words", BAD, ids=[f"{k}-{w[:40]}" for k, _, w in BAD])
def test_bad_params_are_one_clear_value_error(kind, params, words):
    with pytest.raises(ValueError) as info:
        JOB_KINDS[kind].check_params(params)
    exc = info.value
    assert type(exc) is ParamsError
    assert words in str(exc)
    assert len(str(exc)) < 400  # a 200,000-character value is quoted short
    assert str(exc) == exc.args[0]  # not quoted like a KeyError's message
    assert isinstance(exc, KeyError)  # what callers caught for an unknown category before


def test_bad_params_store_no_job_and_the_cli_says_which(tmp_path, capsys):
    home = tmp_path / "home"
    with pytest.raises(ValueError, match="per_part must be a whole number from 1 to 200, "
                                         "got 0"):
        jobs.create_job(home, "templates_build", {"category": "mug", "per_part": 0})
    code = cli.main(["--home", str(home), "templates", "build", "--category", "mug",
                     "--seed", "-1", "--workers", "0"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == ("partgrasp: error: seed must be a whole number from 0 to "
                   f"{MAX_SEED}, got -1\n")
    code = cli.main(["--home", str(home), "evaluate", "--category", "chair", "--workers", "0"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("partgrasp: error: unknown category 'chair' (known: ")
    with open_store(home) as store:
        assert store.counts()["jobs"] == 0
