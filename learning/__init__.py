"""Tabular reinforcement learning on the testbed's discrete worlds (and any gymnasium env with discrete spaces).

Recommended import::

    from learning import QLearning, SARSA, EpsilonGreedy, Softmax, Linear, train, evaluate

- agents (:mod:`learning.agents`): ``QLearning``, ``SARSA``, ``ExpectedSARSA``,
  ``DoubleQLearning``, ``MonteCarloControl`` — ``Agent(n_states, n_actions, *, alpha,
  gamma, policy, q_init, seed)``; ``agent.save(path)`` / ``load_agent(path, env)``;
- action selection (:mod:`learning.policies`): ``Greedy``, ``EpsilonGreedy``, ``Softmax``
  with ``Constant``, ``Linear`` and ``Exponential`` schedules;
- eligibility traces (:mod:`learning.traces`): ``SARSALambda``, ``WatkinsQLambda``,
  ``TrueOnlineSARSALambda`` (``lam``, ``trace``), and ``TDLambda`` / ``TrueOnlineTDLambda``
  for prediction;
- loops (:mod:`learning.train`): ``train``, ``evaluate``, ``train_seeds``;
- linear agents on tile-coded features (:mod:`learning.linear`): semi-gradient SARSA,
  Q-learning, Expected SARSA, SARSA(λ) and true online SARSA(λ);
- planning baselines (:mod:`learning.planning`): value iteration and policy evaluation
  from a model, used to check what the agents learn; POMDPs (:mod:`learning.pomdp`,
  :mod:`learning.pbvi`, :mod:`learning.belief_policies`).
"""

from .agents import (AGENTS, SARSA, DoubleQLearning, ExpectedSARSA, MonteCarloControl, QLearning, TabularAgent,
                     check_agent_fits, load_agent, make_agent)
from .policies import Constant, EpsilonGreedy, Exponential, Greedy, Linear, Softmax
from .traces import (LAMBDA_AGENTS, SARSALambda, TDLambda, TrueOnlineSARSALambda, TrueOnlineTDLambda,
                     WatkinsQLambda)
from .train import EvalResult, SeedsResult, TrainResult, evaluate, train, train_seeds

from .linear import LINEAR_AGENTS, LINEAR_OF  # noqa: E402

AGENTS.update(LAMBDA_AGENTS)  # make_agent and load_agent know them by name
AGENTS.update(LINEAR_AGENTS)

__all__ = ["AGENTS", "LAMBDA_AGENTS", "LINEAR_AGENTS", "LINEAR_OF", "SARSA", "SARSALambda", "TDLambda", "TrueOnlineSARSALambda",
           "TrueOnlineTDLambda", "WatkinsQLambda", "Constant", "DoubleQLearning", "EpsilonGreedy", "EvalResult", "ExpectedSARSA",
           "Exponential", "Greedy", "Linear", "MonteCarloControl", "QLearning", "SeedsResult", "Softmax",
           "TabularAgent", "TrainResult", "check_agent_fits", "evaluate", "load_agent", "make_agent", "train",
           "train_seeds"]
