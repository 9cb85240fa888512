"""The ward as a PettingZoo ``ParallelEnv``: one agent per patient.

An agent is present from its patient's arrival until its discharge
(``terminations``) or the end of its own horizon (``truncations``). Each
step every present agent observes its own state only and bids; the
mechanism allocates, and the true dynamics move every patient with the
simulator's own health uniforms, so ``reset(seed=trial)`` is that trial of
``scenario simulate``: agents that bid as the simulator's agents bid
(``aucmdp.policies.regret``) get its rewards and allocations to the bit.

The stepping is Rust's (``aucmdp._aucmdp.WardCore``); this class adds the
spaces and PettingZoo's attributes.

Observation (a float64 vector; ``env.layout`` names the slices):
``step`` (the agent's own step since its arrival; its last observation,
when it leaves, is of the step after its last), ``health`` (0 healthy,
1 sick, 2 critical), ``had`` (a flag per pathway position it has had),
``holding`` (the position it holds, -1 for none) and ``left`` (the steps of
that use left after this one), ``eligible`` (a flag per resource it can
receive now); with ``model=True`` also its own model: ``pathway`` (its
resource per position, -1 past its length), ``health_model`` (4 categories
x 3 levels), ``obtention`` (3 levels x first, next) and ``criticality``.

Info: ``{"granted": r}`` when the agent was granted resource ``r`` in the
step, ``{}`` otherwise.

Action: ``{"bid": MultiBinary(M), "amount": Box(M)}``: a bid on each
resource whose flag is set, of that amount. No flag set (or ``None``) is no
bid. Under ``fcfs`` and ``sickest-first`` a bid is a declaration whose
amount nobody reads.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import _aucmdp
from ._aucmdp import Population, Scenario

__all__ = ["WardEnv"]


class WardEnv(ParallelEnv):
    """The patients of one draw of a scenario, under one bid mechanism.

    ``scenario`` is a ``Scenario`` or a path to a scenario file;
    ``patients`` (and ``resources``, ``pathway_length``, ``beliefs``,
    ``rate`` where the scenario sweeps them) or ``point`` (an index into
    ``scenario.points()``) choose the sweep point, ``draw`` the draw. Or
    give a drawn ``population`` instead. ``mechanism`` is any bid
    mechanism (``aucmdp.mechanisms()`` less ``uct``). ``model=True`` puts
    each agent's own model in its observation.

    Each observation is an array of its own, never changed by a later
    step while anything holds a reference to it (the env keeps each
    agent's last two arrays and writes one again only once nothing
    outside holds it). ``reuse_observations=True``
    gives each agent one observation array
    for the whole env, written in place by every step and reset (as
    Gymnasium's vector envs do with ``copy=False``): a step costs less,
    and an observation kept past the next step must be copied
    (``obs[a].copy()``). The values are the same as without it.
    """

    metadata = {"name": "aucmdp_ward_v0", "render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str | os.PathLike | None = None,
        patients: int | None = None,
        draw: int = 0,
        mechanism: str = "regret-iterative",
        *,
        point: int | None = None,
        resources: int | None = None,
        pathway_length: int | None = None,
        beliefs: str | None = None,
        rate: float | None = None,
        population: Population | None = None,
        model: bool = False,
        reuse_observations: bool = False,
    ):
        if population is None:
            if scenario is None:
                raise _aucmdp.Error("give a scenario (or a population)")
            if not isinstance(scenario, Scenario):
                scenario = Scenario.load(os.fspath(scenario))
            population = scenario.draw(
                draw,
                point=point,
                patients=patients,
                resources=resources,
                pathway_length=pathway_length,
                beliefs=beliefs,
                rate=rate,
            )
        self.population = population
        self._core = _aucmdp.WardCore(population, mechanism, model, reuse_observations)
        self.reuse_observations = reuse_observations
        self.mechanism = self._core.mechanism
        self.n_resources = self._core.n_resources
        self.pathway_length = self._core.pathway_length
        self.possible_agents = list(self._core.possible_agents)
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents = []
        self.render_mode = None
        self.layout = {name: slice(a, b) for name, a, b in self._core.layout}
        low, high = self._core.observation_bounds()
        low, high = np.array(low), np.array(high)
        m = self.n_resources
        self._observation_spaces = {
            a: spaces.Box(low, high, dtype=np.float64) for a in self.possible_agents
        }
        self._action_spaces = {
            a: spaces.Dict(
                {
                    "bid": spaces.MultiBinary(m),
                    "amount": spaces.Box(-np.inf, np.inf, shape=(m,), dtype=np.float64),
                }
            )
            for a in self.possible_agents
        }
        # Each space has a seed of its own from the start, so that two
        # wards built alike sample alike, agents that arrive later included
        # (PettingZoo's seed test seeds only the agents present at reset).
        for i, a in enumerate(self.possible_agents):
            self._observation_spaces[a].seed(i)
            self._action_spaces[a].seed(i)
        self._trial = -1

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Starts trial ``seed`` (without one, the trial after the last)."""
        self._trial = int(seed) if seed is not None else self._trial + 1
        obs, infos, self.agents = self._core.reset(self._trial)
        return obs, infos

    def step(self, actions: dict[str, Any]):
        obs, rewards, terms, truncs, infos, self.agents = self._core.step(actions)
        return obs, rewards, terms, truncs, infos

    # The whole ward at once, for vectorised bidders: arrays with a row per
    # patient (``possible_agents`` order) instead of dicts per agent. The
    # same trial as ``step``: the two may be mixed within a trial.

    def reset_batch(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``reset``, returning ``(observations N x L, present N)``."""
        self.reset(seed=seed)
        return self._core.observe_batch()

    def step_batch(self, bid, amount):
        """One step from ``bid`` (N x M flags) and ``amount`` (N x M); rows
        of patients not taking part are ignored. Returns ``(observations,
        rewards, terminated, truncated, present)``, a row or entry per
        patient (rewards and ends only for those that took part)."""
        obs, rewards, terms, truncs, present, self.agents = self._core.step_batch(bid, amount)
        return obs, rewards, terms, truncs, present

    @property
    def trial(self) -> int:
        return self._core.trial

    @property
    def step_index(self) -> int:
        """The step under way, the run's (from 0)."""
        return self._core.step_index

    @property
    def finished(self) -> bool:
        return self._core.finished

    def allocations(self) -> list[tuple[int, int, int]]:
        """Every grant so far: ``(step, patient, resource)``."""
        return self._core.allocations()

    def totals(self) -> list[float]:
        """Each patient's total reward so far, summed in step order."""
        return self._core.totals()

    def document(self) -> dict:
        """The trial so far as ``scenario simulate --json`` prints it."""
        return self._core.document()

    def observe(self, agent: str) -> np.ndarray:
        return self._core.observe(self._index[agent])

    def policy(self, agent: str) -> _aucmdp.Solution:
        """The agent's solved MDP as its patient plans with it now: its
        own, or under ``learned`` and ``priced`` beliefs the one the trial
        so far has given it (the same object until it changes)."""
        return self._core.policy(self._index[agent])

    def prices(self) -> tuple[int, np.ndarray] | None:
        """Under ``priced`` beliefs, the last solve's prices: ``(from,
        prices)``, the step of the solve and a row per step from it, a
        price per resource. ``None`` under the other modes."""
        return self._core.prices()

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass
