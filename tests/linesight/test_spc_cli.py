"""``linesight spc`` end to end with CliRunner: CSV in, JSON out, exit 2 on bad input."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from inspection.spc import xbar_r_chart
from linesight.commands import spc as spc_command

# qcc `orangejuice`, samples 1-54 (30 Phase I, 24 after the process change), n = 50.
ORANGEJUICE = [
    12,
    15,
    8,
    10,
    4,
    7,
    16,
    9,
    14,
    10,
    5,
    6,
    17,
    12,
    22,
    8,
    10,
    5,
    13,
    11,
    20,
    18,
    24,
    15,
    9,
    12,
    7,
    13,
    9,
    6,
]
ORANGEJUICE += [9, 6, 12, 5, 6, 4, 6, 3, 7, 6, 2, 4, 3, 6, 5, 4, 8, 5, 6, 7, 5, 6, 3, 5]
# Montgomery Table 9.1.
MONTGOMERY_9_1 = [
    9.45,
    7.99,
    9.29,
    11.66,
    12.16,
    10.18,
    8.04,
    11.46,
    9.20,
    10.34,
    9.03,
    11.47,
    10.51,
    9.40,
    10.08,
]
MONTGOMERY_9_1 += [
    9.37,
    10.62,
    10.31,
    8.52,
    10.84,
    10.90,
    9.33,
    12.29,
    11.50,
    10.60,
    11.08,
    10.38,
    11.62,
    11.31,
    10.52,
]


@pytest.fixture
def app() -> typer.Typer:
    """The spc command registered on its own app, as linesight.cli registers it."""
    app, simulate = typer.Typer(), typer.Typer()
    spc_command.register(app, simulate)

    @app.command("noop")  # a second command, so that typer keeps `spc` as a subcommand
    def _noop() -> None: ...

    return app


@pytest.fixture
def oj_csv(tmp_path):
    path = tmp_path / "oj.csv"
    pd.DataFrame({"sample": range(1, 55), "nok": ORANGEJUICE, "inspected": 50}).to_csv(
        path, index=False
    )
    return path


def run(app, *args):
    result = CliRunner().invoke(app, ["spc", *map(str, args)])
    payload = json.loads(result.stdout) if result.exit_code == 0 else None
    return result, payload


def error(app, *args) -> str:
    result = CliRunner().invoke(app, ["spc", *map(str, args)])
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    return result.stderr


def test_p_chart_prints_qcc_orangejuice_limits(app, oj_csv, tmp_path):
    first30 = tmp_path / "oj30.csv"
    pd.read_csv(oj_csv).head(30).to_csv(first30, index=False)
    result, d = run(
        app, "p", "--csv", first30, "--value", "nok", "--size", "inspected", "--max-iterations", 1
    )
    assert result.exit_code == 0, result.output
    assert d["schema"] == "linesight.spc/1" and d["chart"] == "p" and d["phase"] == 1
    assert d["parameters"]["center"] == pytest.approx(0.2313333, abs=5e-8)
    panel = d["panels"][0]
    assert panel["lcl"][0] == pytest.approx(0.05242755, abs=5e-9)
    assert panel["ucl"][0] == pytest.approx(0.4102391, abs=5e-8)
    assert [f["point"] for f in d["flagged"] if "WE1" in f["rules"]] == [15, 23]
    assert d["source"] == {
        "csv": str(first30),
        "value": "nok",
        "size": "inspected",
        "subgroup": None,
    }
    assert result.stdout.startswith('{\n  "schema"')  # indent 2


def test_phase_one_then_frozen_limits_from_the_json(app, oj_csv, tmp_path):
    first30 = tmp_path / "oj30.csv"
    pd.read_csv(oj_csv).head(30).to_csv(first30, index=False)
    _, phase1 = run(
        app, "p", "--csv", first30, "--value", "nok", "--size", "inspected", "--max-iterations", 2
    )
    assert phase1["excluded"] == [15, 23] and phase1["parameters"]["center"] == pytest.approx(0.215)
    limits = tmp_path / "limits.json"
    limits.write_text(json.dumps(phase1))
    result, d = run(
        app, "p", "--csv", oj_csv, "--value", "nok", "--size", "inspected", "--limits-from", limits
    )
    assert result.exit_code == 0, result.output
    assert d["phase"] == 2 and d["n_points"] == 54 and d["excluded"] == []
    assert d["panels"][0]["ucl"][40] == pytest.approx(0.3892972, abs=5e-8)
    assert [f["point"] for f in d["flagged"] if "WE1" in f["rules"]] == [15, 21, 23, 41]
    assert d["source"]["limits_from"] == str(limits)


def test_p_chart_from_ok_nok_decisions_per_part(app, tmp_path):
    path = tmp_path / "decisions.csv"
    days = ["2026-12-01"] * 4 + ["2026-12-02"] * 5 + ["2026-12-03"] * 3
    decisions = ["OK", "NOK", "OK", "OK", "OK", "OK", "nok", "NOK", "OK", "OK", "OK", "OK"]
    pd.DataFrame({"day": days, "decision": decisions}).to_csv(path, index=False)
    result, d = run(app, "p", "--csv", path, "--value", "decision", "--subgroup", "day")
    assert result.exit_code == 0, result.output
    assert d["labels"] == ["2026-12-01", "2026-12-02", "2026-12-03"]
    assert d["sizes"] == [4, 5, 3]
    assert d["panels"][0]["statistic"] == pytest.approx([0.25, 0.4, 0.0])
    assert d["parameters"]["center"] == pytest.approx(3 / 12)


def test_xbar_r_groups_rows_by_subgroup_like_the_core(app, tmp_path):
    rng = np.random.default_rng(5)
    groups = np.round(20 + rng.normal(0, 0.3, (12, 4)), 3)
    path = tmp_path / "lengths.csv"
    pd.DataFrame({"shift": np.repeat(np.arange(101, 113), 4), "length_mm": groups.ravel()}).to_csv(
        path, index=False
    )
    result, d = run(
        app,
        "xbar-r",
        "--csv",
        path,
        "--value",
        "length_mm",
        "--subgroup",
        "shift",
        "--rules",
        "nelson",
    )
    assert result.exit_code == 0, result.output
    core = xbar_r_chart(groups, rules="nelson")
    assert d["labels"] == list(range(101, 113))
    assert d["parameters"]["sigma"] == pytest.approx(core.sigma)
    assert d["panels"][0]["ucl"] == pytest.approx(core.ucl.tolist())
    assert [p["name"] for p in d["panels"]] == ["xbar", "r"]


def test_ewma_and_cusum_montgomery_with_known_parameters(app, tmp_path):
    path = tmp_path / "conc.csv"
    pd.DataFrame({"x": MONTGOMERY_9_1}).to_csv(path, index=False)
    known = ("--target", 10, "--sigma", 1)
    result, d = run(app, "ewma", "--csv", path, "--value", "x", *known, "--lambda", 0.1, "--L", 2.7)
    assert result.exit_code == 0, result.output
    assert d["phase"] == 2 and d["design"]["lambda"] == 0.1 and d["design"]["limits"] == "exact"
    assert [f["point"] for f in d["flagged"]] == [29, 30]
    assert d["panels"][0]["statistic"][0] == pytest.approx(9.945)
    _, d = run(app, "cusum", "--csv", path, "--value", "x", *known, "--k", 0.5, "--h", 5)
    assert d["panels"][0]["statistic"][28] == pytest.approx(5.28)
    assert d["flagged"] == [{"point": 29, "rules": ["WE1"]}, {"point": 30, "rules": ["WE1"]}]
    _, d = run(
        app,
        "ewma",
        "--csv",
        path,
        "--value",
        "x",
        *known,
        "--lambda",
        0.1,
        "--L",
        2.7,
        "--asymptotic",
    )
    assert d["design"]["limits"] == "asymptotic"


def test_imr_phase_two_needs_only_target_and_sigma(app, tmp_path):
    path = tmp_path / "t.csv"
    pd.DataFrame({"cycle_s": [10.0, 10.5, 13.5, 9.5]}).to_csv(path, index=False)
    result, d = run(
        app, "imr", "--csv", path, "--value", "cycle_s", "--target", 10, "--sigma", 1, "--phase", 2
    )
    assert result.exit_code == 0, result.output
    assert d["flagged"][0] == {"point": 3, "rules": ["WE1"]}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["pareto", "--value", "nok"], "unknown chart 'pareto'; valid: p, np, c, u"),
        (
            ["p", "--value", "defects", "--size", "inspected"],
            "no column 'defects' (given as --value); columns are: sample, nok, inspected",
        ),
        (["p", "--value", "nok"], "needs --size COL"),
        (["c", "--value", "nok", "--size", "inspected"], "use the u chart"),
        (
            ["imr", "--value", "nok", "--subgroup", "sample"],
            "--subgroup does not apply to the imr chart",
        ),
        (["xbar-s", "--value", "nok"], "needs --subgroup COL"),
        (
            ["p", "--value", "nok", "--size", "inspected", "--lambda", "0.2"],
            "--lambda applies to the ewma chart only",
        ),
        (["ewma", "--value", "nok", "--lambda", "1.5"], "--lambda must be in (0, 1]"),
        (["cusum", "--value", "nok", "--L", "3"], "--L does not apply to the cusum chart"),
        (
            ["p", "--value", "nok", "--size", "inspected", "--sigma", "1"],
            "--sigma does not apply to the p chart",
        ),
        (
            ["p", "--value", "nok", "--size", "inspected", "--target", "1.2"],
            "--target must be a fraction",
        ),
        (
            ["p", "--value", "nok", "--size", "inspected", "--phase", "2"],
            "--phase 2 needs frozen parameters",
        ),
        (
            ["imr", "--value", "nok", "--target", "1", "--sigma", "1", "--phase", "1"],
            "use --phase 2",
        ),
        (["imr", "--value", "nok", "--rules", "minitab"], "valid: we, nelson, none"),
        (
            ["imr", "--value", "nok", "--exclude", "N2"],
            "--exclude: rule(s) N2 not in rule set 'we'",
        ),
        (
            ["ewma", "--value", "nok", "--exclude", "WE1"],
            "--exclude applies to Shewhart charts only",
        ),
    ],
)
def test_bad_options_exit_2_with_a_specific_message(app, oj_csv, args, message):
    chart, *rest = args
    assert message in error(app, chart, "--csv", oj_csv, *rest)


def test_bad_csv_contents_name_the_column_and_line(app, tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("day,nok,n\n1,3,50\n2,three,50\n3,,50\n")
    assert "column 'nok' has 1 empty cell(s) (line 4)" in error(
        app, "p", "--csv", path, "--value", "nok", "--size", "n"
    )
    path.write_text("day,nok,n\n1,3,50\n2,three,50\n")
    assert "non-numeric value(s): line 3: 'three'" in error(
        app, "p", "--csv", path, "--value", "nok", "--size", "n"
    )
    path.write_text("day,nok,n\n1,60,50\n2,3,50\n")
    assert "point 1 has 60 nonconforming of only 50" in error(
        app, "p", "--csv", path, "--value", "nok", "--size", "n"
    )


def test_too_few_points_and_missing_files(app, tmp_path):
    path = tmp_path / "one.csv"
    path.write_text("x\n1.5\n")
    assert "at least 2 points" in error(app, "imr", "--csv", path, "--value", "x")
    empty = tmp_path / "empty.csv"
    empty.write_text("x\n")
    assert "no data rows" in error(app, "imr", "--csv", empty, "--value", "x")
    assert "no such file" in error(app, "imr", "--csv", tmp_path / "nope.csv", "--value", "x")


def test_limits_from_must_hold_the_same_chart(app, oj_csv, tmp_path):
    _, phase1 = run(app, "np", "--csv", oj_csv, "--value", "nok", "--size", "inspected")
    limits = tmp_path / "np.json"
    limits.write_text(json.dumps(phase1))
    args = ("--csv", oj_csv, "--value", "nok", "--size", "inspected", "--limits-from", limits)
    assert "holds limits of a np chart, not p" in error(app, "p", *args)
    assert "either --limits-from or --target" in error(app, "np", *args, "--target", "0.1")
    limits.write_text("{not json")
    assert "not a readable JSON file" in error(app, "np", *args)
