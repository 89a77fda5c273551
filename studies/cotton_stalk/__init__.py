"""The cotton-stalk study (Processes 2024, 12(8), 1770): the paper's calibration chain run on
warpdem's own simulations. Run it with ``warpdem study studies/cotton_stalk``."""
