#!/usr/bin/env python3
"""Tune a linear bidder against the paper's regret bid on a small ward.

Every patient bids the same linear function of its own observation on each
resource it is eligible for (a bid only where the amount is positive): the
features are a constant, its own step over the horizon, its health (one
flag per level) and the share of its pathway it has had. Random search
over the weights, each candidate scored by the average reward per patient
over training trials; the best is then scored on other trials, beside the
paper's regret bid on the same trials (common random numbers: the same
trial is the same health randomness for both).

    python examples/python/tune_bidder.py              # about 10 s
    python examples/python/tune_bidder.py --budget 4 --trials 2   # CI
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from aucmdp.env import WardEnv
from aucmdp.policies import regret

HERE = os.path.dirname(os.path.abspath(__file__))
DEMO = os.path.join(HERE, "..", "..", "scenarios", "demo.toml")


def features(env, obs: np.ndarray) -> np.ndarray:
    lay = env.layout
    health = int(obs[lay["health"]][0])
    had = obs[lay["had"]]
    return np.array(
        [
            1.0,
            obs[lay["step"]][0] / env.population.horizon,
            health == 0,
            health == 1,
            health == 2,
            had.mean() if had.size else 0.0,
        ]
    )


def linear(env, w: np.ndarray):
    m = env.n_resources
    eligible = env.layout["eligible"]

    def act(agent: str, obs: np.ndarray) -> dict:
        amount = float(features(env, obs) @ w)
        bid = np.zeros(m, np.int8)
        if amount > 0:
            bid[obs[eligible] > 0.5] = 1
        return {"bid": bid, "amount": np.full(m, amount)}

    return act


def score(env, actor, trials) -> float:
    """The average reward per patient over `trials`."""
    total = 0.0
    for trial in trials:
        obs, _ = env.reset(seed=trial)
        while env.agents:
            obs, *_ = env.step({a: actor(a, obs[a]) for a in env.agents})
        total += sum(env.totals()) / len(env.possible_agents)
    return total / len(trials)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=DEMO, help="scenario file (default: the demo ward)")
    ap.add_argument("--patients", type=int, default=6)
    ap.add_argument("--mechanism", default="regret-iterative")
    ap.add_argument("--budget", type=int, default=200, help="candidate weight vectors to try")
    ap.add_argument("--trials", type=int, default=20, help="trials per score")
    ap.add_argument("--seed", type=int, default=0, help="the search's own seed")
    args = ap.parse_args()
    if args.budget < 1 or args.trials < 1:
        ap.error("--budget and --trials must be at least 1")

    started = time.perf_counter()
    env = WardEnv(args.scenario, patients=args.patients, draw=0, mechanism=args.mechanism)
    rng = np.random.default_rng(args.seed)
    train = range(args.trials)
    # Held-out trials: other health randomness than the search saw.
    test = range(100_000, 100_000 + args.trials)

    best_w, best = None, -np.inf
    for _ in range(args.budget):
        w = rng.normal(size=6)
        s = score(env, linear(env, w), train)
        if s > best:
            best_w, best = w, s
    tuned = score(env, linear(env, best_w), test)
    paper = score(env, regret(env), test)
    print(
        f"{args.mechanism}, N = {args.patients}, {args.budget} candidates x {args.trials} trials: "
        f"best training score {best:.3f}"
    )
    print(f"linear bidder (tuned):  {tuned:.3f} average reward per patient over {args.trials} held-out trials")
    print(f"paper's regret bid:     {paper:.3f} average reward per patient over the same trials")
    print(f"weights: {np.array2string(best_w, precision=3)}; {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
