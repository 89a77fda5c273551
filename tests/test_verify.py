"""The pytest suite runs the same checks as ``warpdem verify``: every one must pass."""

import json

import pytest

from warpdem.cli import main
from warpdem.verify import run_all

ROWS = None


def _rows():
    global ROWS
    if ROWS is None:
        ROWS = run_all()
    return ROWS


def test_every_chung_ooi_test_is_present():
    """Tests 1-8 of Chung & Ooi (2011) all appear, each for two materials, plus the MFiX checks."""
    tests = {r.test for r in _rows()}
    for k in range(1, 9):
        assert len([t for t in tests if t.startswith(f"chung-ooi-{k} ")]) == 2, k
    assert any(t.startswith("mfix-dem02") for t in tests)
    assert any(t.startswith("mfix-dem04") for t in tests)


@pytest.mark.parametrize("k", range(1, 9))
def test_chung_ooi_checks_pass(k):
    """Each Chung-Ooi test's quantities are within the docs/physics.md §7 tolerances of theory."""
    failed = [
        (r.test, r.quantity, r.value, r.reference)
        for r in _rows()
        if r.test.startswith(f"chung-ooi-{k} ") and not r.passed
    ]
    assert not failed


def test_mfix_checks_pass():
    """Bounce apex heights and the slide-to-roll transition match their analytic solutions."""
    failed = [
        (r.test, r.quantity, r.value, r.reference)
        for r in _rows()
        if r.test.startswith("mfix") and not r.passed
    ]
    assert not failed


def test_hertz_peaks_within_one_percent():
    """Tests 1-2: peak force, maximum overlap and contact time within 1 % (docs/physics.md §7)."""
    rows = [r for r in _rows() if r.test.startswith(("chung-ooi-1", "chung-ooi-2")) and "[" in r.quantity]
    assert len(rows) >= 12 and all(r.rel_error < 0.01 and r.tolerance <= 0.01 for r in rows)


def test_verify_cli_json_has_the_documented_keys(capsys):
    """``warpdem verify --json`` prints a list of objects with test, quantity, value, reference,
    rel_error, passed."""
    assert main(["verify", "--json", "--tests", "3", "--no-classic"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out and all(
        {"test", "quantity", "value", "reference", "rel_error", "passed"} <= set(o) for o in out
    )
    assert all(o["passed"] for o in out)
