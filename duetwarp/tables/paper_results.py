"""The RoboDuet paper's reported numbers as data (ablation table:data, transfer table:embodiment).

Values are stored exactly as printed in the paper (mean, std).  Each ablation row has a ``scale``:
printed value x scale = SI value (e.g. the ablation table is "scaled by 10^-2", so the printed
``v_x = 0.32`` means 0.0032 m/s and the printed workspace ``85.79`` means 0.8579 m^3, which matches the
transfer table's 0.8579).  The survival row is printed in % and is not scaled (98.20 % in both tables).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "VARIANTS",
    "MODES",
    "ROBOTS",
    "MetricRow",
    "ABLATION_ROWS",
    "ABLATION",
    "TRANSFER",
    "TRANSFER_SCALE",
    "ablation_row",
    "paper_ablation_si",
    "paper_transfer",
]

#: Columns of the ablation table, in the paper's order.
VARIANTS: tuple[str, ...] = ("Unified", "Two-Stage", "Cooperative", "RoboDuet")
#: "still": all velocity commands zero; "move": random velocity commands during evaluation.
MODES: tuple[str, ...] = ("still", "move")
#: Rows of the transfer table (X + ARX5), in the paper's order.
ROBOTS: tuple[str, ...] = ("Go1", "Go2", "A1")


@dataclass(frozen=True)
class MetricRow:
    """One ablation-table row: metric key, LaTeX-free label, SI unit, group, print scale, direction."""

    key: str
    label: str
    unit: str
    group: str
    scale: float  # printed value * scale = SI value
    lower_is_better: bool


#: Ablation-table rows in the paper's order (keys match duetwarp.tables.metrics.summarize_metrics).
ABLATION_ROWS: tuple[MetricRow, ...] = (
    MetricRow("vx", "v_x", "m/s", "Velocity Tracking", 1e-2, True),
    MetricRow("vy", "v_y", "m/s", "Velocity Tracking", 1e-2, True),
    MetricRow("wz", "ω_z", "rad/s", "Velocity Tracking", 1e-2, True),
    MetricRow("l", "l", "m", "Position Tracking", 1e-2, True),
    MetricRow("p", "p", "rad", "Position Tracking", 1e-2, True),
    MetricRow("y", "y", "rad", "Position Tracking", 1e-2, True),
    MetricRow("D", "D", "m", "Position Tracking", 1e-2, True),
    MetricRow("alpha", "α", "rad", "Orientation Tracking", 1e-2, True),
    MetricRow("beta", "β", "rad", "Orientation Tracking", 1e-2, True),
    MetricRow("gamma", "γ", "rad", "Orientation Tracking", 1e-2, True),
    MetricRow("zeta", "ζ", "rad", "Orientation Tracking", 1e-2, True),
    MetricRow("survival", "Survival Rate", "%", "Survival Rate", 1.0, False),
    MetricRow("workspace", "Workspace", "m³", "Workspace", 1e-2, False),
)

_M = tuple[float, float]


def _row(*pairs: _M) -> dict[str, _M]:
    """Map the four (mean, std) pairs of one mode onto VARIANTS."""
    assert len(pairs) == len(VARIANTS)
    return dict(zip(VARIANTS, pairs))


#: ABLATION[mode][metric_key][variant] = (mean, std) as printed (multiply by the row's scale for SI).
ABLATION: dict[str, dict[str, dict[str, _M]]] = {
    "still": {
        "vx": _row((0.43, 0.00), (0.47, 0.00), (0.30, 0.00), (0.32, 0.00)),
        "vy": _row((0.45, 0.00), (0.44, 0.00), (0.36, 0.00), (0.34, 0.00)),
        "wz": _row((0.37, 0.00), (0.35, 0.00), (0.33, 0.00), (0.32, 0.00)),
        "l": _row((4.25, 0.04), (4.13, 0.00), (1.90, 0.02), (1.97, 0.00)),
        "p": _row((22.62, 0.00), (21.37, 0.12), (17.42, 0.03), (18.81, 0.05)),
        "y": _row((12.01, 0.01), (11.52, 0.04), (7.94, 0.00), (7.43, 0.00)),
        "D": _row((14.47, 0.01), (13.84, 0.01), (10.79, 0.01), (11.08, 0.00)),
        "alpha": _row((44.15, 0.03), (47.76, 0.03), (40.46, 0.05), (39.17, 0.02)),
        "beta": _row((60.41, 0.13), (62.86, 0.08), (48.89, 0.03), (45.44, 0.02)),
        "gamma": _row((52.33, 0.01), (54.74, 0.03), (43.56, 0.04), (39.38, 0.04)),
        "zeta": _row((51.15, 0.01), (53.46, 0.02), (48.18, 0.00), (47.14, 0.00)),
        "survival": _row((87.35, 0.78), (95.66, 0.06), (94.49, 0.03), (98.20, 0.01)),
        "workspace": _row((51.36, 0.46), (60.10, 0.05), (84.08, 0.06), (85.79, 0.02)),
    },
    "move": {
        "vx": _row((12.16, 0.02), (11.47, 0.00), (9.83, 0.05), (9.7, 0.00)),
        "vy": _row((17.10, 0.00), (16.84, 0.02), (15.91, 0.00), (15.42, 0.00)),
        "wz": _row((61.83, 0.03), (62.06, 0.03), (60.82, 0.05), (60.59, 0.02)),
        "l": _row((4.01, 0.01), (4.25, 0.01), (1.88, 0.00), (1.91, 0.02)),
        "p": _row((21.93, 0.11), (22.45, 0.07), (17.06, 0.03), (18.09, 0.01)),
        "y": _row((12.15, 0.00), (11.43, 0.00), (7.70, 0.00), (7.22, 0.00)),
        "D": _row((13.56, 0.02), (13.05, 0.01), (10.58, 0.00), (10.75, 0.00)),
        "alpha": _row((42.50, 0.08), (47.63, 0.07), (43.22, 0.04), (39.89, 0.01)),
        "beta": _row((56.74, 0.04), (63.25, 0.15), (45.29, 0.01), (47.58, 0.03)),
        "gamma": _row((52.36, 0.03), (54.38, 0.05), (42.74, 0.02), (39.01, 0.00)),
        "zeta": _row((50.58, 0.00), (53.03, 0.01), (48.36, 0.00), (47.53, 0.00)),
        "survival": _row((93.03, 1.34), (99.09, 0.01), (98.56, 0.02), (99.96, 0.00)),
        "workspace": _row((78.96, 0.04), (81.30, 0.02), (86.71, 0.01), (87.05, 0.01)),
    },
}

#: TRANSFER[robot][metric]["still"|"move"] as printed: workspace in m^3, survival in % (no std given).
TRANSFER: dict[str, dict[str, dict[str, float]]] = {
    "Go1": {"workspace": {"still": 0.8579, "move": 0.8705}, "survival": {"still": 98.20, "move": 99.96}},
    "Go2": {"workspace": {"still": 0.8552, "move": 0.8216}, "survival": {"still": 96.32, "move": 93.21}},
    "A1": {"workspace": {"still": 0.8416, "move": 0.8121}, "survival": {"still": 97.07, "move": 94.34}},
}
#: Transfer table is printed unscaled (printed value * 1.0 = SI value, m^3 / %).
TRANSFER_SCALE: dict[str, float] = {"workspace": 1.0, "survival": 1.0}


def ablation_row(key: str) -> MetricRow:
    """The MetricRow of an ablation metric key (KeyError with the valid keys if unknown)."""
    for row in ABLATION_ROWS:
        if row.key == key:
            return row
    raise KeyError(f"unknown ablation metric {key!r}; valid: {[r.key for r in ABLATION_ROWS]}")


def paper_ablation_si(mode: str, variant: str, key: str) -> tuple[float, float]:
    """Paper ablation (mean, std) of one cell converted to SI units (m, rad, m/s, m^3; survival %)."""
    mean, std = ABLATION[mode][key][variant]
    s = ablation_row(key).scale
    return mean * s, std * s


def paper_transfer(robot: str, key: str, mode: str) -> float:
    """Paper transfer-table value for robot (Go1/Go2/A1), key (workspace m^3 / survival %), mode."""
    return TRANSFER[robot][key][mode] * TRANSFER_SCALE[key]
