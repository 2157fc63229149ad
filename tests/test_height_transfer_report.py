"""Height-transfer scenario: the hold-level D / theta per transition and the relaxed-threshold column
(issue 47 item 4)."""

from __future__ import annotations

import math

import numpy as np

from duetwarp.evaluation import scenarios
from duetwarp.evaluation.report import height_transfer_table_markdown


def _result(success: int, relaxed: int) -> dict:
    rows = [{"transition": t, "trials": 15, "success": success, "relaxed": relaxed, "pick_D": 0.012 * (i + 1),
             "pick_theta": math.radians(6.0 + i), "place_D": 0.02, "place_theta": math.radians(25.0)}
            for i, t in enumerate(("0->20", "20->60", "60->100", "100->0"))]
    return {"transitions": rows, "success": 4 * success, "total": 60, "relaxed_success": 4 * relaxed,
            "relaxed_threshold": {"D_m": 0.05, "theta_rad": math.radians(30.0)}}


def test_table_has_the_relaxed_column_and_hold_errors() -> None:
    """The table states what the paper's number measures, adds the relaxed count per method and a hold-level table
    with D [m] and theta [deg] per transition."""
    text = height_transfer_table_markdown({"RoboDuet": _result(0, 3), "FB+IK": _result(2, 5)})
    assert "teleoperated" in text and "D <= 5 cm and theta <= 30 deg" in text
    header = next(line for line in text.splitlines() if line.startswith("| Method") and "Avg (ours, relaxed)" in line)
    rows = [line for line in text.splitlines() if line.startswith("| RoboDuet") or line.startswith("| FB+IK")]
    assert header and rows[0].rstrip(" |").endswith("12/60") and rows[1].rstrip(" |").endswith("20/60")
    hold = [line for line in text.splitlines() if line.startswith("| RoboDuet | 20->60")]
    assert hold and "0.024" in hold[0] and "7.0" in hold[0] and "25.0" in hold[0]


def test_scenario_counts_relaxed_holds(monkeypatch) -> None:
    """run_height_transfer (short phases, 2 envs) reports hold-level errors for every transition, and its relaxed
    count follows the relaxed thresholds: infinite ones count every trial that neither collided nor fell, zero ones
    none, and it is never below the strict count."""
    from duetwarp.simulation.env import DuetEnv
    from duetwarp.simulation.env_config import EnvConfig

    env = DuetEnv("go1_arx5", 2, device="cpu", stage=2, cfg=EnvConfig().replace(seed=0, randomize=False))

    def policy(views) -> None:  # the PD-held default pose: the EE stays where it is
        views.leg_actions.zero_()
        views.arm_actions.zero_()

    kw = dict(trials=2, reach_s=0.3, hold_s=0.1, walk_s=0.1, settle_s=0.1)
    monkeypatch.setattr(scenarios, "RELAXED_DISTANCE", math.inf)
    monkeypatch.setattr(scenarios, "RELAXED_ANGLE", math.inf)
    loose = scenarios.run_height_transfer(env, policy, **kw)
    for row in loose["transitions"]:
        assert row["relaxed"] >= row["success"]
        assert row["relaxed"] <= row["trials"] - max(row["collided"], row["fell"])
        if row["collided"] == 0 and row["fell"] == 0:
            assert row["relaxed"] == row["trials"]
        assert all(np.isfinite(row[k]) and row[k] >= 0 for k in ("pick_D", "pick_theta", "place_D", "place_theta"))
        assert row["pick_height_cm"] in (0, 20, 60, 100)
    # the 0 cm target lies ~0.4 m below a default-posed EE: the hold's D says so
    assert loose["transitions"][0]["pick_D"] > 0.2
    monkeypatch.setattr(scenarios, "RELAXED_DISTANCE", 0.0)
    strict = scenarios.run_height_transfer(env, policy, **kw)
    assert strict["relaxed_success"] == 0 and strict["relaxed_threshold"]["D_m"] == 0.0
