"""The numbers published in Cuenca et al., Tables 1-4, in one place.

Table 1 (simulation) and Table 4 (experiment) give, per networked output, the accumulated
error ``E`` against nominal, its index ``J1`` (%), the overshoot deviation ``O`` and its
index ``J2`` (%). Tables 2 and 3 give DI-P under plant/model mismatch: rows are indexed
by ``r`` (% decrement of tau), columns by ``q`` (% decrement of K).

>>> TABLE1["dd-p"]["J1"], TABLE1["dd-p"]["J2"]
(42.09, 85.64)
>>> TABLE2["J3"][1][2]  # r = 8, q = 30
8.36
"""

from __future__ import annotations

from typing import Any

STRATEGIES_TABLE1 = ("dd-np", "dd-p", "di-p")
"""Rows of Tables 1 and 4, in the paper's order."""

TABLE1: dict[str, dict[str, float]] = {
    "dd-np": {"E": 291.19, "J1": 0.0, "O": 0.047, "J2": 0.0},
    "dd-p": {"E": 168.64, "J1": 42.09, "O": 0.007, "J2": 85.64},
    "di-p": {"E": 0.02, "J1": 99.0, "O": 0.0, "J2": 100.0},
}
"""Table 1: cost indexes in simulation."""

Q_VALUES = (0.0, 20.0, 30.0)
"""Columns of Tables 2 and 3: % decrement of K."""

R_VALUES = (0.0, 8.0, 12.0)
"""Rows of Tables 2 and 3: % decrement of tau."""

TABLE2: dict[str, Any] = {
    "q": list(Q_VALUES),
    "r": list(R_VALUES),
    "E": [[0.0, 183.46, 302.60], [59.82, 248.62, 373.11], [88.56, 280.65, 407.19]],
    "J3": [[100.0, 54.94, 25.68], [85.31, 38.94, 8.36], [78.25, 31.07, 0.0]],
}
"""Table 2: accumulated error E_W and index J3 of DI-P under mismatch."""

TABLE3: dict[str, Any] = {
    "q": list(Q_VALUES),
    "r": list(R_VALUES),
    "O": [[0.0, 0.0087, 0.0142], [0.0027, 0.0117, 0.0169], [0.0041, 0.0130, 0.0182]],
    "J4": [[100.0, 52.19, 21.97], [85.16, 35.71, 7.14], [77.47, 28.57, 0.0]],
}
"""Table 3: overshoot deviation O_W and index J4 of DI-P under mismatch."""

TABLE4: dict[str, dict[str, float]] = {
    "dd-np": {"E": 290.55, "J1": 0.0, "O": 0.042, "J2": 0.0},
    "dd-p": {"E": 207.53, "J1": 28.58, "O": 0.012, "J2": 70.80},
    "di-p": {"E": 19.53, "J1": 93.28, "O": 0.001, "J2": 97.62},
}
"""Table 4: cost indexes in the real-time experiment."""
