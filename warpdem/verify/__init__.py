"""Verification against theory: Chung & Ooi (2011) tests 1–8 and the MFiX DEM02/DEM04 checks.

``run_all()`` returns a list of :class:`Check` rows; ``warpdem verify`` prints them.
"""

from warpdem.verify.checks import Check, check

__all__ = ["Check", "check", "run_all"]


def run_all(chung_ooi_tests=None, classic: bool = True) -> list[Check]:
    from warpdem.verify import chung_ooi
    from warpdem.verify import classic as classic_mod

    rows = chung_ooi.run(chung_ooi_tests)
    if classic:
        rows += classic_mod.run()
    return rows
