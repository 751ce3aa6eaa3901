"""Published SPC data sets used by the known-answer tests.

Sources
-------
qcc: Scrucca, L., qcc R package, ``data/*.txt`` (github.com/luca-scr/qcc), the
data of Montgomery's *Introduction to Statistical Quality Control*; qcc's
vignette (``docs/articles/qcc.html``) prints the chart values the tests expect.
Montgomery Table 9.1: 30 observations, the first 20 from N(10, 1) and the last
10 from N(11, 1) (Examples 9.1 and 9.2), as transcribed in several public
repositories that reproduce the book's tables.
"""

from __future__ import annotations

import numpy as np
import pytest

# qcc `pistonrings`, samples 1-40 of 5 (Montgomery Table 6.3 holds samples 1-25): inside diameter, mm.
PISTONRINGS = np.array(
    [
        [74.030, 74.002, 74.019, 73.992, 74.008],
        [73.995, 73.992, 74.001, 74.011, 74.004],
        [73.988, 74.024, 74.021, 74.005, 74.002],
        [74.002, 73.996, 73.993, 74.015, 74.009],
        [73.992, 74.007, 74.015, 73.989, 74.014],
        [74.009, 73.994, 73.997, 73.985, 73.993],
        [73.995, 74.006, 73.994, 74.000, 74.005],
        [73.985, 74.003, 73.993, 74.015, 73.988],
        [74.008, 73.995, 74.009, 74.005, 74.004],
        [73.998, 74.000, 73.990, 74.007, 73.995],
        [73.994, 73.998, 73.994, 73.995, 73.990],
        [74.004, 74.000, 74.007, 74.000, 73.996],
        [73.983, 74.002, 73.998, 73.997, 74.012],
        [74.006, 73.967, 73.994, 74.000, 73.984],
        [74.012, 74.014, 73.998, 73.999, 74.007],
        [74.000, 73.984, 74.005, 73.998, 73.996],
        [73.994, 74.012, 73.986, 74.005, 74.007],
        [74.006, 74.010, 74.018, 74.003, 74.000],
        [73.984, 74.002, 74.003, 74.005, 73.997],
        [74.000, 74.010, 74.013, 74.020, 74.003],
        [73.988, 74.001, 74.009, 74.005, 73.996],
        [74.004, 73.999, 73.990, 74.006, 74.009],
        [74.010, 73.989, 73.990, 74.009, 74.014],
        [74.015, 74.008, 73.993, 74.000, 74.010],
        [73.982, 73.984, 73.995, 74.017, 74.013],
        [74.012, 74.015, 74.030, 73.986, 74.000],
        [73.995, 74.010, 73.990, 74.015, 74.001],
        [73.987, 73.999, 73.985, 74.000, 73.990],
        [74.008, 74.010, 74.003, 73.991, 74.006],
        [74.003, 74.000, 74.001, 73.986, 73.997],
        [73.994, 74.003, 74.015, 74.020, 74.004],
        [74.008, 74.002, 74.018, 73.995, 74.005],
        [74.001, 74.004, 73.990, 73.996, 73.998],
        [74.015, 74.000, 74.016, 74.025, 74.000],
        [74.030, 74.005, 74.000, 74.016, 74.012],
        [74.001, 73.990, 73.995, 74.010, 74.024],
        [74.015, 74.020, 74.024, 74.005, 74.019],
        [74.035, 74.010, 74.012, 74.015, 74.026],
        [74.017, 74.013, 74.036, 74.025, 74.026],
        [74.010, 74.005, 74.029, 74.000, 74.020],
    ]
)

# qcc `orangejuice`: nonconforming cans in samples of 50; samples 1-30 are Phase I.
ORANGEJUICE = np.array(
    [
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
    + [9, 6, 12, 5, 6, 4, 6, 3, 7, 6, 2, 4, 3, 6, 5, 4, 8, 5, 6, 7, 5, 6, 3, 5]
)

# qcc `circuit`: nonconformities per inspection unit of 100 printed circuit boards, Phase I samples 1-26.
CIRCUIT = np.array(
    [
        21,
        24,
        16,
        12,
        15,
        5,
        28,
        20,
        31,
        25,
        20,
        24,
        16,
        19,
        10,
        17,
        13,
        22,
        18,
        39,
        30,
        24,
        16,
        19,
        17,
        15,
    ]
)

# qcc `pcmanufact`: nonconformities in samples of 5 computers.
PCMANUFACT = np.array([10, 12, 8, 14, 10, 16, 11, 7, 10, 15, 9, 5, 7, 11, 12, 6, 8, 10, 7, 5])

# qcc `viscosity`: Phase I batches 1-20.
VISCOSITY = np.array(
    [34.05, 34.40, 33.59, 35.96, 34.70, 33.51, 33.79, 34.04, 34.52, 33.75]
    + [33.27, 33.71, 34.03, 34.58, 34.02, 33.97, 34.05, 34.04, 33.73, 34.05]
)

# Montgomery Table 9.1.
MONTGOMERY_9_1 = np.array(
    [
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
    + [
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
)


@pytest.fixture
def pistonrings() -> np.ndarray:
    """(40, 5) float64: piston ring diameters, mm; the first 25 subgroups are Phase I."""
    return PISTONRINGS.copy()


@pytest.fixture
def orangejuice() -> np.ndarray:
    """(54,) nonconforming cans per sample of 50; the first 30 are Phase I."""
    return ORANGEJUICE.copy()


@pytest.fixture
def circuit() -> np.ndarray:
    return CIRCUIT.copy()


@pytest.fixture
def pcmanufact() -> np.ndarray:
    return PCMANUFACT.copy()


@pytest.fixture
def viscosity() -> np.ndarray:
    return VISCOSITY.copy()


@pytest.fixture
def montgomery_9_1() -> np.ndarray:
    return MONTGOMERY_9_1.copy()
