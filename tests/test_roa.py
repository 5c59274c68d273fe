"""Region-of-attraction sweep: convergence and time-to-converge from the streaming per-window maxima."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quadctl.errors import ConfigError
from quadctl.roa import roa_axes, run_roa
from quadctl.sim import ExitStatus

pytestmark = pytest.mark.filterwarnings("ignore::quadctl.errors.NonPhysicalInertiaWarning")


#: Seconds per run: 90° about z at 5 rad/s takes Lee 2.6 s to converge with the attitude-first mixer (which gives
#: up yaw when the rotors saturate; 3 s sufficed with air-mode), the random axis 3.8 s, plus the 1 s hold.
DURATION = 5.0


@pytest.fixture(scope="module")
def lee_roa():
    """Lee on the paper-table4 plant: 0°, 90°, 180° about x, z and a random axis; rates 0 and 5 rad/s."""
    return run_roa(["lee"], angles_deg=[0, 90, 180], rates=[0, 5], axes=roa_axes(1)[[0, 2, 7]], duration=DURATION)


@pytest.mark.slow
def test_sweep_shapes_and_consistency(lee_roa) -> None:
    r = lee_roa
    assert r.converged.shape == r.t_converge.shape == r.status.shape == (1, 3, 3, 2)
    assert np.all(r.status == ExitStatus.COMPLETED)
    assert np.array_equal(np.isnan(r.t_converge), ~r.converged)  # a time iff converged
    assert np.all(r.final_error_deg[r.converged] < r.threshold_deg)
    assert np.all(r.final_error_deg[~r.converged] >= r.threshold_deg)


@pytest.mark.slow
def test_convergence_from_0_and_90_degrees(lee_roa) -> None:
    r = lee_roa
    assert r.converged[0, :2].all()
    assert np.all(r.t_converge[0, 0, :, 0] == 0.0)  # at the goal from the start
    assert np.all(r.t_converge[0, 1] > 0.0) and np.all(r.t_converge[0, 1] <= DURATION - r.hold)


@pytest.mark.slow
def test_lee_stays_at_the_antipodal_equilibrium_without_a_rate(lee_roa) -> None:
    """Lee's e_R = ½(R_dᵀR − RᵀR_d)∨ vanishes at 180°: an equilibrium (almost-global, not global, attraction).
    An initial rate moves it off, and then it converges."""
    r = lee_roa
    assert not r.converged[0, 2, :, 0].any()
    assert np.allclose(r.final_error_deg[0, 2, :, 0], 180.0, atol=1e-6)
    assert r.converged[0, 2, :, 1].all()
    s = r.summary()["lee"]
    assert s["all_converged_up_to_deg"] == {"0": 90.0, "5": 180.0}
    assert s["converged_fraction"] == pytest.approx(15 / 18)


@pytest.mark.slow
def test_results_are_saved(lee_roa, tmp_path: Path) -> None:
    paths = lee_roa.save(tmp_path)
    assert [p.name for p in paths] == ["roa.csv", "roa.json", "roa.md", "roa.png"]
    assert len((tmp_path / "roa.csv").read_text().splitlines()) == 1 + 18
    assert "| lee |" in lee_roa.text()


def test_roa_needs_an_attitude_scenario() -> None:
    with pytest.raises(ConfigError, match="--scenario"):
        run_roa(["lee"], scenario="hover", angles_deg=[0], rates=[0], duration=1.0)
    with pytest.raises(ConfigError, match="--angles"):
        run_roa(["lee"], angles_deg=[190], rates=[0], duration=1.0)
