"""The active-set step (`fitting.active_set`): channels of a colour parameter held on their
bounds, and the early end of a start far behind an earlier one."""

from __future__ import annotations

import math

import numpy as np
import optimistix as optx
from recovery_tables import model_table, relative_errors

from brdf import get_model
from fitting import FitOptions, fit
from fitting.active_set import ABANDON_FACTOR, PROBE_STEPS, _held_notes, search
from fitting.engine import _stages
from fitting.options import DEFAULT_MAX_STEPS
from fitting.transforms import model_transforms

GGX_METAL = {"kd": (0.05, 0.04, 0.02), "ks": (0.6, 0.4, 0.2), "roughness": 0.3,
             "f0": (1.0, 0.7, 0.3)}  # fmt: skip
"""f0's red channel on its upper bound; the other channels inside the range."""


def test_a_channel_on_its_bound_is_held_and_the_fit_is_exact(directions):
    """A joint ggx search (no projection) of a noiseless table creeps towards f0's red
    bound (its column of the Jacobian vanishes there); after the probe that channel alone
    is held at 1, and the others converge to the exact fit, long before max_steps."""
    table = model_table("ggx", GGX_METAL, directions, 0.0, seed=0)
    result = fit("ggx", table.to_samples(stride=12), restarts=0, projection=False)
    assert result.status == "converged", result.message
    assert "f0[R] held at its upper bound 1 (an exact fit on the bound)" in result.message
    assert result.iterations < 2 * PROBE_STEPS
    assert float(result.params["f0"][0]) == 1.0
    for k, err in relative_errors(result, GGX_METAL).items():
        assert np.all(err <= 1e-9), f"{k}: got {result.params[k]}"


def test_held_notes_name_each_channel_and_its_gradient():
    bounds = {("f0", 2): (0.0, -1), ("f0", 0): (1.0, 1), ("roughness", None): (1.0, 1)}
    gradient = {("f0", 0): -2.0, ("f0", 2): 3.0, ("roughness", None): -0.5}
    notes = _held_notes(bounds, gradient)
    assert notes == {
        "f0": "f0[R] held at its upper bound 1 (active bound: d loss / d f0[R] = -2 points "
        "out of the range); f0[B] held at its lower bound 0 (active bound: d loss / d f0[B] "
        "= 3 points out of the range)",
        "roughness": "roughness held at its upper bound 1 (active bound: d loss / d "
        "roughness = -0.5 points out of the range)",
    }
    assert _held_notes({("f0", 1): (1.0, 1)}, None) == {
        "f0": "f0[G] held at its upper bound 1 (an exact fit on the bound)"
    }


def _stand_in_search(best_loss: float, free_loss: float = 1.0, near: bool = False) -> list:
    """The solves a search runs when every solve stops at its step budget (a stand-in
    solver: no compile), the free ones at `free_loss`, away from any bound or (`near`) with
    f0's three channels near their upper bound, a held solve converging at loss 2 (worse
    than the free search: rejected), an earlier start having reached `best_loss` (the floor:
    1e-12); returns (step budget, the held channels or None) for each solve."""
    model = get_model("ggx")
    problem = _stages(model, FitOptions(projection=False))[0]
    transforms = model_transforms(model)
    u0 = {k: np.zeros(model.parameter(k).shape) for k in problem.search_names}  # mid-range
    if near:
        u0["f0"] = np.array([1.40, 1.45, 1.50])  # s within 0.01 of 1
    solves = []

    def run(phase, u, arrays):
        held = arrays.get("held_mask")
        solves.append((phase.max_steps, None if held is None else held["f0"].tolist()))
        if held is None:
            return {"u": u, "loss": free_loss, "steps": phase.max_steps,
                    "result": optx.RESULTS.max_steps_reached}  # fmt: skip
        gradient = {"fixed": {}, "held_channels": {"f0": np.zeros(3)}}
        return {"u": u, "loss": 2.0, "steps": 5, "result": optx.RESULTS.successful,
                "bound_gradient": gradient}  # fmt: skip

    out = search(problem, u0, {}, transforms, np.float64, run, 1e-12, best_loss)
    assert out["steps"] == sum(budget for budget, held in solves if held is None)
    assert out["loss"] == free_loss
    return solves


def test_a_start_far_behind_an_earlier_one_ends_after_its_probe():
    """An earlier exact fit (loss at most the floor) or a loss below 1 / ABANDON_FACTOR ends
    an unconverged search after its probe; otherwise it runs to max_steps."""
    rest = DEFAULT_MAX_STEPS - PROBE_STEPS
    for ahead in (1e-13, 0.99 / ABANDON_FACTOR):
        assert _stand_in_search(ahead) == [(PROBE_STEPS, None)]
        assert _stand_in_search(ahead, near=True) == [(PROBE_STEPS, None)]  # no hold either
    for ahead in (math.inf, 1.01 / ABANDON_FACTOR, 2.0):
        assert _stand_in_search(ahead) == [(PROBE_STEPS, None), (rest, None)]


def test_an_exact_fit_ends_the_search_before_any_hold():
    assert _stand_in_search(math.inf, free_loss=1e-13, near=True) == [(PROBE_STEPS, None)]


def test_a_converged_wrong_hold_ends_the_larger_sets():
    """f0's three channels are near their bound; holding the closest (blue) converges to a
    higher loss, so the sets that also hold green and red are not tried."""
    rest = DEFAULT_MAX_STEPS - PROBE_STEPS
    held_blue = (PROBE_STEPS, [False, False, True])
    assert _stand_in_search(math.inf, near=True) == [(PROBE_STEPS, None), held_blue, (rest, None)]
