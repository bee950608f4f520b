"""The closed loop of Simulation I on MuJoCo converges to the derived plant's
as the contact stiffens (issue 23, item 3).

Sim I's path and start without its events (they act on the derived plant's
parameters, which MuJoCo has not: see :mod:`wmr_control.studies.slip`), the
OASMC in the sampled loop at Ts = 5 ms, a floor of friction 5 (no wheel
slides: the reported slip is the soft contact's creep), MuJoCo's timestep a
quarter of the contact's time constant. The reference is the same loop on
the derived Gibbs–Appell plant, which cannot slip: the two share the
controller and the path, nothing of the plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from wmr_control.core.signals import METRIC_NAMES

pytest.importorskip("mujoco")

SAMPLE_TIME = 0.005
FRICTION = 5.0
#: Contact time constants (s), the default (4 ms) first.
TIMECONSTS = (0.004, 0.002, 0.001)


def _errors(t_final: float) -> tuple[dict, list[dict]]:
    """The ideal loop's Table 3, and per time constant the largest |error| in
    ``v`` (m/s) and ``psidot`` (rad/s), the entries' relative deviations, the
    largest slip (m/s) and least wheel load (N)."""
    from wmr_control import closed_loop
    from wmr_control.blocks.reference import PATHS
    from wmr_control.loop.scenarios import SCENARIOS
    from wmr_control.physics import mujoco_plant
    from wmr_control.physics.mjcf import Contact

    path, start = PATHS["sim1"](), SCENARIOS["sim1"].plant_state
    ideal = closed_loop(path, controller="oasmc", sample_time=SAMPLE_TIME).simulate(t_final, start)
    rows = []
    for tc in TIMECONSTS:
        plant = mujoco_plant(friction=FRICTION, timestep=tc / 4, contact=Contact(timeconst=tc))
        loop = closed_loop(path, controller="oasmc", sample_time=SAMPLE_TIME, plant=plant)
        res = loop.simulate(t_final, start)
        assert np.allclose(res.time, ideal.time)  # the same samples, compared one by one
        rows.append(
            {
                "v": float(np.abs(np.asarray(res["v"]) - np.asarray(ideal["v"])).max()),
                "psidot": float(
                    np.abs(np.asarray(res["psidot"]) - np.asarray(ideal["psidot"])).max()
                ),
                "dev": {m: res.metrics[m] / ideal.metrics[m] - 1 for m in METRIC_NAMES},
                "slip": float(np.abs(np.r_[res["slip_R"], res["slip_L"]]).max()),
                "load": float(np.minimum(res["normal_R"], res["normal_L"]).min()),
            }
        )
    return ideal.metrics, rows


def _assert_converges(rows: list[dict], at_default: dict) -> None:
    for signal in ("v", "psidot"):
        errors = [row[signal] for row in rows]
        # first order in the time constant: each halving at least 0.4 and at
        # most 0.65 of the error before (measured 0.49 to 0.53)
        ratios = np.array(errors[1:]) / np.array(errors[:-1])
        assert np.all((ratios > 0.4) & (ratios < 0.65)), (signal, errors)
        assert errors[0] < at_default[signal], (signal, errors)
    worst = [max(abs(d) for d in row["dev"].values()) for row in rows]
    assert worst[0] < at_default["table3"], rows[0]["dev"]
    assert worst[-1] < 0.5 * worst[0], worst  # Table 3 converges too
    for row in rows:
        assert row["load"] > 5.0  # N: both wheels stay loaded, nothing lifts
        assert row["slip"] < 1e-3  # m/s: creep, no sliding


def test_sim1_closed_loop_converges_to_the_derived_plant_as_the_contact_stiffens():
    """Sim I's first second (the start 0.3 m off the path, the catch-up).

    Measured (MuJoCo 4.1.0): the largest error in v 1.57e-3, 7.8e-4,
    3.9e-4 m/s and in psidot 4.65e-3, 2.39e-3, 1.21e-3 rad/s at 4, 2, 1 ms;
    Table 3's entries within 1.2 % at the default 4 ms (0.3 % at 1 ms).
    """
    _, rows = _errors(1.0)
    _assert_converges(rows, {"v": 2.5e-3, "psidot": 7e-3, "table3": 0.02})


@pytest.mark.slow
def test_sim1_closed_loop_converges_through_the_hard_braking():
    """Sim I's first 3 s, through the braking at 1.2 s that lifts a wheel on a
    floor of friction 2 or less (docs/physics.md): at friction 5 it keeps
    14 N on each wheel.

    Measured: v 9.8e-3, 5.2e-3, 2.6e-3 m/s; psidot 4.7e-3, 2.4e-3,
    1.2e-3 rad/s; Table 3 within 1.3 % at 4 ms (0.3 % at 1 ms).
    """
    _, rows = _errors(3.0)
    _assert_converges(rows, {"v": 0.015, "psidot": 7e-3, "table3": 0.02})
