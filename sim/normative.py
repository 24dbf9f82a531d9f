"""Normative knee flexion curve for plots and sim self-checks (data constants, no file I/O).

Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M (2011). A multiple-task gait analysis approach:
kinematic, kinetic and EMG reference data for healthy young and adult subjects. Gait &
Posture 33(1):6-13. Adult group, natural speed; mean and SD (deg) at 0..100 % of the cycle
(the same data as tuner/data/bovi2011_adult_natural.csv, checked by
tests/tuner/test_normative.py). sim/ does not import tuner/, so it keeps this compact copy.
"""

from __future__ import annotations

from typing import Final

import numpy as np

PCT: Final = np.arange(101, dtype=np.float64)
MEAN_DEG: Final = np.array(
    [
    7.9442, 9.3200, 10.2695, 10.9819, 11.8556, 13.1445, 14.7270, 16.2353, 17.4389, 18.3224,
    18.9571, 19.3298, 19.4375, 19.2883, 18.9579, 18.5434, 18.0906, 17.6325, 17.1691, 16.6901,
    16.1916, 15.6681, 15.1284, 14.5704, 13.9914, 13.3903, 12.7671, 12.1326, 11.4912, 10.8510,
    10.2221, 9.6180, 9.0578, 8.5617, 8.1445, 7.8052, 7.5406, 7.3465, 7.2268, 7.1942, 7.2513,
    7.4106, 7.6854, 8.0827, 8.6124, 9.2655, 10.0289, 10.8961, 11.8662, 12.9400, 14.1226,
    15.4564, 16.9623, 18.6818, 20.6374, 22.8262, 25.2490, 27.8992, 30.7783, 33.8728, 37.1557,
    40.5492, 43.9525, 47.2588, 50.3681, 53.2126, 55.7434, 57.9361, 59.7752, 61.2555, 62.3540,
    63.0506, 63.3755, 63.3466, 62.9933, 62.3261, 61.3192, 59.9969, 58.3663, 56.4413, 54.2312,
    51.7171, 48.9137, 45.8103, 42.4314, 38.8077, 34.9506, 30.9366, 26.8217, 22.7251, 18.7413,
    15.0018, 11.6329, 8.7447, 6.4672, 4.8483, 3.9790, 3.8085, 4.3612, 5.5060, 7.0135,
    ]
)  # fmt: skip
SD_DEG: Final = np.array(
    [
    3.5228, 3.4006, 3.3591, 3.4641, 3.7053, 3.9470, 4.1198, 4.2389, 4.3652, 4.5152, 4.6385,
    4.6996, 4.7237, 4.7657, 4.8813, 5.0589, 5.2236, 5.3495, 5.4356, 5.4961, 5.5427, 5.5690,
    5.5739, 5.5464, 5.4890, 5.4017, 5.2955, 5.1867, 5.0782, 4.9786, 4.8831, 4.7853, 4.6864,
    4.5932, 4.5145, 4.4524, 4.4081, 4.3754, 4.3546, 4.3398, 4.3242, 4.3068, 4.2790, 4.2427,
    4.1946, 4.1407, 4.1011, 4.0826, 4.1039, 4.1680, 4.2743, 4.4559, 4.7069, 5.0235, 5.3721,
    5.7002, 6.0093, 6.2810, 6.5325, 6.7628, 6.9427, 7.0561, 7.0741, 6.9832, 6.8024, 6.5435,
    6.2385, 5.9118, 5.5931, 5.3197, 5.1079, 4.9457, 4.8399, 4.7832, 4.7829, 4.8328, 4.9498,
    5.1180, 5.3380, 5.6084, 5.9255, 6.2669, 6.6449, 7.0196, 7.3845, 7.7258, 7.9914, 8.1979,
    8.2951, 8.2651, 8.0963, 7.7801, 7.3258, 6.7922, 6.2341, 5.6903, 5.2504, 4.8257, 4.5050,
    4.2540, 4.0749,
    ]
)  # fmt: skip
TARGET_PEAK_DEG: Final = np.array([19.44, 7.19, 63.38, 3.81])
"""Per-phase extremum of the mean curve (STF max, STE min, SWF max, SWE min), deg: the
extremum sample at whole percent, to 0.01 deg (tuner.normative.target_time_features refines
it below the sample; tests/tuner/test_normative.py holds the two equal at the sample)."""
TARGET_PEAK_FRAC: Final = np.array([0.12, 0.39, 0.72, 0.97])
"""Per-phase extremum time as a fraction of the cycle (whole percent, as TARGET_PEAK_DEG)."""
