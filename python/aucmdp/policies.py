"""Actors for ``aucmdp.env.WardEnv``: ``actor(agent, observation) -> action``.

``regret(env)`` is the paper's agent: it reads its state off its own
observation and bids what its own solved MDP says, exactly as the
simulator's agents bid (``agent::Patient::request``): its regret for the
auctions, its ``Q`` for ``value-iterative``, and for ``fcfs`` and
``sickest-first`` a declaration of every resource it is eligible for.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from . import _aucmdp

__all__ = ["regret", "regret_batch", "nobid", "play", "Actor"]

Actor = Callable[[str, np.ndarray], dict]

#: The mechanisms that serve by public attributes, whatever the bids say.
HEURISTICS = ("fcfs", "sickest-first")


def nobid(env) -> Actor:
    """An actor that never bids."""
    m = env.n_resources

    def act(agent: str, obs: np.ndarray) -> dict:
        return {"bid": np.zeros(m, np.int8), "amount": np.zeros(m)}

    return act


def regret(env, kind: str | None = None) -> Actor:
    """The paper's bid under ``env``'s mechanism (``kind`` "regret" or
    "value" to choose the amount instead)."""
    m = env.n_resources
    lay = env.layout
    step_at, health_at = lay["step"].start, lay["health"].start
    had, holding, left = lay["had"], lay["holding"].start, lay["left"].start
    eligible = lay["eligible"]
    declare = env.mechanism in HEURISTICS and kind is None
    if kind is None:
        kind = "value" if env.mechanism == "value-iterative" else "regret"

    def act(agent: str, obs: np.ndarray) -> dict:
        bid = np.zeros(m, np.int8)
        amount = np.zeros(m)
        if declare:
            bid[obs[eligible] > 0.5] = 1
            return {"bid": bid, "amount": amount}
        bits, hold, rest = _aucmdp.observed_state(
            obs[had].tolist(), float(obs[holding]), float(obs[left])
        )
        for r, a in env.policy(agent).bids(
            kind, int(obs[step_at]), int(obs[health_at]), bits, hold, rest
        ):
            bid[r] = 1
            amount[r] = a
        return {"bid": bid, "amount": amount}

    return act


def regret_batch(env, kind: str | None = None):
    """``regret`` for the whole ward at once, for ``env.step_batch``:
    ``bids() -> (bid N x M, amount N x M)``, each row from that patient's
    own solved MDP at its own state (``agent::Patient::request`` in Rust,
    the simulator's own call)."""

    def bids():
        return env._core.paper_bids(kind)

    return bids


def play(env, actor: Actor, seed: int | None = None) -> dict:
    """One whole trial of ``env`` with every agent played by ``actor``;
    returns ``env.document()`` (``scenario simulate --json``'s)."""
    obs, _ = env.reset(seed=seed)
    while env.agents:
        actions = {a: actor(a, obs[a]) for a in env.agents}
        obs, *_ = env.step(actions)
    return env.document()
