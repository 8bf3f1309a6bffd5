"""The paper profile reproduces the paper's figures (Table 1 spread, k_x/k_y, alpha)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.world import World

CPR = 4096
D_NOM = 0.038


def _odometer_mm(scenario: str, seed: int, wheel: int, quad) -> float:
    c = World(scenario, "paper", seed=seed, speed_mps=1.2).run()
    n, bad = quad(c.edge_line, c.edge_level, wheel)
    assert bad == 0
    return n * math.pi * D_NOM / CPR * 1000.0


@pytest.mark.parametrize(
    ("scenario", "wheel", "k"), [("straight-x", 0, 1.00654), ("straight-y", 1, 1.00724)]
)
def test_table1_mean_and_run_to_run_spread(scenario, wheel, k, quad):
    """Paper Table 1: the robot stops when its odometer reads 5000 mm; the true distance is
    then 5000 * 5000 / (odometer reading for a true 5000 mm). Avg 5032.7 (X) / 5036.2 (Y),
    sample std 2.6 mm (X) / 2.0 mm (Y): the profile targets 2.6 mm on both axes."""
    l2 = np.array([5000.0 * 5000.0 / _odometer_mm(scenario, s, wheel, quad) for s in range(24)])
    assert l2.mean() == pytest.approx(5000.0 * k, abs=2.5)
    spread = l2.std(ddof=1)
    assert 1.8 < spread < 3.5, spread


def test_alpha_path_shows_the_axis_error():
    """Fig. 6 decomposition: along X the Y wheel reads -sin(alpha) of the distance."""
    w = World("alpha-path", "paper", seed=0)
    c = w.run()
    first_leg = c.truth_x_c_m < 1.999
    t_leg_end = np.flatnonzero(~first_leg)[0]
    y_read = c.truth_travel_y_m[t_leg_end]
    x_moved = c.truth_x_c_m[t_leg_end] - c.truth_x_c_m[0]
    alpha_est = -math.asin(y_read / x_moved)
    assert alpha_est == pytest.approx(math.radians(0.62), abs=math.radians(0.06))


def test_true_calibration_follows_the_catalogue_conventions():
    w = World("straight-x", "paper", seed=0)
    cal, nom = w.true_calibration(), w.nominal_config()
    assert cal["k_x"] == pytest.approx(1.00654) and cal["k_y"] == pytest.approx(1.00724)
    assert cal["alpha_rad"] == pytest.approx(math.radians(0.62))
    assert nom["k_x"] == 1.0 and nom["alpha_rad"] == 0.0
    assert nom["counts_per_rev_x"] == 4096 and nom["wheel_diameter_x_m"] == 0.038
    assert math.hypot(nom["centre_x_m"], nom["centre_y_m"]) == pytest.approx(0.15)
    assert cal["x_wheel_offset_m"] == pytest.approx(nom["x_wheel_offset_m"] + 0.0005)
    assert cal["gyro_scale"] == pytest.approx(1 / 1.0003)
    from protocol.catalogue import PARAMS_BY_NAME

    for name, value in cal.items():
        PARAMS_BY_NAME[name].to_raw(value)  # every key is a parameter, every value in range
