"""ChartResult's JSON form (1-based points, null for NaN) and the Phase II round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from inspection.spc import (
    CHARTS,
    SCHEMA,
    ProcessParameters,
    chart_function,
    imr_chart,
    p_chart,
    xbar_s_chart,
)


def test_to_dict_numbers_points_from_one(orangejuice):
    r = p_chart(orangejuice[:30], np.full(30, 50))
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["schema"] == SCHEMA and d["chart"] == "p" and d["phase"] == 1
    assert d["excluded"] == [15, 21, 23]
    assert {"point": 15, "rules": ["WE1", "WE2"]} in d["flagged"]
    assert d["panels"][0]["flagged"] == d["flagged"]
    assert d["sizes"] == [50] * 30 and d["n_points"] == 30
    assert d["parameters"] == {"center": r.center, "sigma": None}


def test_nan_becomes_null_and_companion_rules_are_prefixed():
    r = imr_chart([1.0, 1.5, 1.0, 2.0, 1.0], center=1.0, sigma=0.1)  # MR UCL 0.369
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    mr = d["panels"][1]
    assert mr["name"] == "mr" and mr["statistic"][0] is None and mr["statistic"][1] == 0.5
    assert d["flagged"] == [
        {"point": 2, "rules": ["WE1", "mr:WE1"]},
        {"point": 3, "rules": ["mr:WE1"]},
        {"point": 4, "rules": ["WE1", "WE2", "mr:WE1"]},  # 2 and 4 beyond 2 sigma: WE2 too
        {"point": 5, "rules": ["mr:WE1"]},
    ]


def test_parameters_round_trip_to_phase_two(pistonrings):
    phase1 = xbar_s_chart(pistonrings[:25], nsigmas=2.5)
    frozen = ProcessParameters.from_dict(json.loads(json.dumps(phase1.to_dict())))
    assert frozen.chart == "xbar-s" and frozen.design["nsigmas"] == 2.5
    phase2 = xbar_s_chart(
        pistonrings, center=frozen.center, sigma=frozen.sigma, nsigmas=frozen.design["nsigmas"]
    )
    assert phase2.phase == 2
    assert phase2.ucl[:25] == pytest.approx(phase1.ucl)
    assert phase2.panels[1].ucl[:25] == pytest.approx(phase1.panels[1].ucl)


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        ({"schema": "other"}, "not a linesight.spc/1 document"),
        ({"schema": SCHEMA, "chart": "p"}, "'parameters'"),
        ({"schema": SCHEMA, "chart": "p", "parameters": {"center": "0.1"}}, "parameters.center"),
        (
            {"schema": SCHEMA, "chart": "imr", "parameters": {"center": 1.0, "sigma": -1}},
            "parameters.sigma",
        ),
    ],
)
def test_bad_limits_documents_name_the_field(payload, message):
    with pytest.raises(ValueError, match=f"old.json: .*{message}"):
        ProcessParameters.from_dict(payload, source="old.json")


def test_result_arrays_are_read_only():
    r = p_chart([1, 2, 3], [10, 10, 10])
    with pytest.raises(ValueError):
        r.ucl[0] = 1.0


def test_chart_registry_lists_valid_names():
    assert list(CHARTS) == ["p", "np", "c", "u", "imr", "xbar-r", "xbar-s", "ewma", "cusum"]
    with pytest.raises(KeyError, match="valid: p, np, c, u, imr"):
        chart_function("pareto")
