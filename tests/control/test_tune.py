"""The tuning problem: parameter vector, optimiser and penalty handling."""
import numpy as np
import pytest

from dbbkit.control.tune import PENALTY, TuningSpace, optimise
from dbbkit.errors import DesignError


def test_space_round_trips_and_rounds_the_order():
    sp = TuningSpace()
    x = np.array([20.0, 30.0, 1.0, 90.0, 2.6, 3.0])
    p = sp.decode(x)
    assert p["ddob_order"] == 3 and p["kv_y_per_s"] == 30.0
    assert np.allclose(sp.encode(p), [20, 30, 1, 90, 3, 3])
    assert sp.integrality() == [False, False, False, False, True, False]
    with pytest.raises(DesignError, match="lo <= hi"):
        TuningSpace(ccc_gain=(2.0, 1.0)).check()


def test_optimise_finds_a_constrained_minimum_and_reports_progress():
    """Minimise (cut-off - 120)^2 with the constraint C <= 1: the optimum sits on the
    constraint; infeasible points score above every feasible one."""
    lines = []

    def score(p):
        if p["ccc_gain"] > 1.0:
            return PENALTY + p["ccc_gain"] - 1.0, False
        return ((p["ddob_cutoff_hz"] - 120.0) / 10) ** 2 + (1.0 - p["ccc_gain"]) \
            + 0.1 * abs(p["ddob_order"] - 2), True

    res = optimise(score, TuningSpace(), maxiter=30, popsize=8, seed=3, progress=lines.append,
                   progress_every_s=0.0)
    assert abs(res.params["ddob_cutoff_hz"] - 120.0) < 5.0
    assert 0.9 < res.params["ccc_gain"] <= 1.0 and res.params["ddob_order"] == 2
    assert res.evaluations > 100 and res.feasible_evaluations < res.evaluations
    assert "evaluated" in lines[-1] and "best" in lines[-1]
    again = optimise(score, TuningSpace(), maxiter=30, popsize=8, seed=3)
    assert again.params == res.params                      # a fixed seed reproduces


def test_optimise_without_feasible_candidates_says_what_to_relax():
    with pytest.raises(DesignError, match="relax"):
        optimise(lambda p: (PENALTY + 1.0, False), TuningSpace(), maxiter=2, popsize=5)
