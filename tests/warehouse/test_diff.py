"""diff_versions on hand-made data: new, vanished, decision flips, one-to-one pairing."""

from __future__ import annotations

import pytest

DAY = "2026-12-01"


def _write(wh, make, version, run_id, finished, records, decisions, day=DAY):
    wh.write_inspection_slice(
        day, "paint-01", version, make.run(run_id, finished), records, decisions
    )


@pytest.fixture
def two_versions(wh, make, v1, v2):
    a, b = v1.model_version, v2.model_version
    old = [
        make.paint("BMP-1-1", (10.0, 10.0), model=a),  # kept (moved 0.3 mm)
        make.paint("BMP-1-1", (50.0, 50.0), model=a),  # vanished
        make.paint("BMP-2-1", (5.0, 5.0), model=a),  # vanished (capture now OK)
        make.paint("BMP-4-1", (1.0, 1.0), model=a),  # capture not in new: not a defect change
    ]
    new = [
        make.paint("BMP-1-1", (10.0, 10.3), model=b),
        make.paint("BMP-1-1", (80.0, 10.0), model=b),  # new
        make.paint("BMP-3-1", (7.0, 7.0), model=b),  # new (capture now NOK)
        make.paint("BMP-5-1", (2.0, 2.0), model=b),  # capture not in old
    ]
    old_dec = [
        make.decision("BMP-1-1", "NOK", 2, model=a),
        make.decision("BMP-2-1", "NOK", 1, model=a),
        make.decision("BMP-3-1", "OK", 0, model=a),
        make.decision("BMP-4-1", "NOK", 1, model=a),
    ]
    new_dec = [
        make.decision("BMP-1-1", "NOK", 2, model=b),
        make.decision("BMP-2-1", "OK", 0, model=b),
        make.decision("BMP-3-1", "NOK", 1, model=b),
        make.decision("BMP-5-1", "NOK", 1, model=b),
    ]
    _write(wh, make, v1, "run-1", "2026-12-02T02:00:00Z", old, old_dec)
    _write(wh, make, v2, "run-2", "2026-12-05T02:00:00Z", new, new_dec)
    return old, new


def test_new_vanished_and_flipped(wh, v1, v2, two_versions):
    old, new = two_versions
    diff = wh.diff_versions(v1, v2)
    got = [
        (r.change, r.capture_id, r.old_record_id, r.new_record_id, r.old_decision, r.new_decision)
        for r in diff.itertuples()
    ]
    assert got == [
        ("vanished", "BMP-1-1", old[1]["record_id"], None, None, None),
        ("new", "BMP-1-1", None, new[1]["record_id"], None, None),
        ("decision_flip", "BMP-2-1", None, None, "NOK", "OK"),
        ("vanished", "BMP-2-1", old[2]["record_id"], None, None, None),
        ("decision_flip", "BMP-3-1", None, None, "OK", "NOK"),
        ("new", "BMP-3-1", None, new[2]["record_id"], None, None),
        ("capture_dropped", "BMP-4-1", None, None, "NOK", None),
        ("capture_added", "BMP-5-1", None, None, None, "NOK"),
    ]
    # both versions are still stored: re-inspection history
    assert len(wh.read_records(version=v1)) == 4 and len(wh.read_records(version=v2)) == 4


def test_tolerance_decides_what_is_the_same_defect(wh, v1, v2, two_versions):
    tight = wh.diff_versions(v1.short_hash, v2.short_hash, tol_mm=0.2)
    changes = tight[tight.capture_id == "BMP-1-1"].change.tolist()
    assert changes == ["vanished", "vanished", "new", "new"]  # the 0.3 mm move now counts
    loose = wh.diff_versions(v1, v2, tol_mm=0.3 + 1e-9)
    assert loose[loose.capture_id == "BMP-1-1"].change.tolist() == ["vanished", "new"]
    with pytest.raises(ValueError, match="tol_mm must be a non-negative number"):
        wh.diff_versions(v1, v2, tol_mm=float("nan"))


def test_pairs_are_one_to_one_greedy_by_distance(wh, make, v1, v2):
    a, b = v1.model_version, v2.model_version
    # old A at 0, old B at 0.6; new X at 0.2, new Y at 0.9 (along u). Greedy: A-X (0.2),
    # then B-Y (0.3); mutual-nearest pairing alone would leave B and Y unpaired.
    old = [make.paint("BMP-1-1", (0.0, 0.0), model=a), make.paint("BMP-1-1", (0.6, 0.0), model=a)]
    new = [make.paint("BMP-1-1", (0.2, 0.0), model=b), make.paint("BMP-1-1", (0.9, 0.0), model=b)]
    _write(
        wh,
        make,
        v1,
        "run-1",
        "2026-12-02T02:00:00Z",
        old,
        [make.decision("BMP-1-1", "NOK", 2, model=a)],
    )
    _write(
        wh,
        make,
        v2,
        "run-2",
        "2026-12-03T02:00:00Z",
        new,
        [make.decision("BMP-1-1", "NOK", 2, model=b)],
    )
    assert wh.diff_versions(v1, v2, tol_mm=0.5).empty
    # with only room for one pair, the closest wins and the other two are changes
    one = wh.diff_versions(v1, v2, tol_mm=0.25)
    assert one.change.tolist() == ["vanished", "new"]
    assert one.old_record_id.tolist()[0] == old[1]["record_id"]
    assert one.new_record_id.tolist()[1] == new[1]["record_id"]


def test_days_and_station_filters(wh, make, v1, v2, two_versions):
    a, b = v1.model_version, v2.model_version
    _write(
        wh,
        make,
        v1,
        "run-1",
        "2026-12-02T02:00:00Z",
        [],
        [make.decision("BMP-9-1", "OK", 0, model=a)],
        day="2026-12-03",
    )
    _write(
        wh,
        make,
        v2,
        "run-2",
        "2026-12-05T02:00:00Z",
        [],
        [make.decision("BMP-9-1", "NOK", 0, model=b)],
        day="2026-12-03",
    )
    assert wh.diff_versions(v1, v2, days=["2026-12-03"]).change.tolist() == ["decision_flip"]
    assert len(wh.diff_versions(v1, v2, days="2026-12-01")) == 8
    assert wh.diff_versions(v1, v2, station="paint-02").empty
