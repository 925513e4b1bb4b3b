"""The cart on its rail, tracked by noisy sensors: the estimation problem and what is done on it.

- :mod:`~estimation.cart.scenarios` — the scenarios (a)–(d) and which estimators apply to each,
  names and settings only (nothing heavy is imported: a command's ``--help`` names them);
- :mod:`~estimation.cart.model` — the cart's exact linear model (``x' = F x + G u``, from
  MuJoCo's implicit damping) and a scenario's seeded runs, the truth from ``mujoco.rollout``;
- :mod:`~estimation.cart.compare` — the filter harness: every (scenario, filter, N) on every
  seed, RMSE, NEES, NIS, time and log-likelihood against MuJoCo's ground truth;
- :mod:`~estimation.cart.sysid` — the damping and the sensor noise identified by MCMC;
- :mod:`~estimation.cart.control` and :mod:`~estimation.cart.closed_loop` — LQR tracking on an
  estimate, in closed loop.

Recommended import::

    from estimation.cart import CartProblem          # the model's names are here too
    from estimation.cart.compare import compare, markdown_table

Example::

    from estimation.cart.compare import compare, markdown_table
    res = compare(["gaussian"], ["kf", "pf"], particles=(200,), seeds=range(3), steps=50)
    print(markdown_table(res.rows))
"""

from .scenarios import SCENARIOS, Scenario, get_scenario

_MODEL = ("CartProblem", "CartRun", "LinearCart", "cart_mass_damping", "linear_cart")


def __getattr__(name: str):
    # the model's names load MuJoCo: only when asked for, so that the scenarios' names stay light
    if name in _MODEL:
        from . import model
        return getattr(model, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["SCENARIOS", "CartProblem", "CartRun", "LinearCart", "Scenario", "cart_mass_damping", "get_scenario",
           "linear_cart"]
