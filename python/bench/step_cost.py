#!/usr/bin/env python3
"""env.step's cost per agent beside the Rust simulator's per patient-step.

For N = 10 and N = 100 on the demo ward (M = 4, K = 4, tau = 40), under
one mechanism: whole trials of `WardEnv` with every agent playing the
paper's regret bid, timing `env.step` alone (the actions are computed
outside the timer), divided by the agents that took part; the same with
`reuse_observations=True` (each agent's one array written in place); with
`env.step_batch` (arrays in and out, a row per patient); and the Rust
simulator (`Simulator::run`, which also forms the bids), divided by its
patient-steps; and the floor, what the dicts and arrays a step returns
cost alone, made as `env.step` makes them (`_aucmdp.protocol_floor`: the
five dicts as copies of a template, and per agent an observation in an
array from the step's pool, a reward and a new, empty info, for as many
agents as a step has on average, without stepping anything or reading an
action). Prints each and the ratios to the simulator, in CPU time of the
timing thread (so that other work on a shared machine does not count;
--wall for wall-clock time), the clock's own cost taken off each timed
step.

    python python/bench/step_cost.py [--trials 50] [--mechanism regret-iterative]
"""

from __future__ import annotations

import argparse
import os

# numpy's BLAS threads spin on a 2-core machine and steal the timed
# thread's core; nothing here multiplies matrices.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import platform
import time

from aucmdp import Scenario, _aucmdp
from aucmdp.env import WardEnv
from aucmdp.policies import regret, regret_batch

HERE = os.path.dirname(os.path.abspath(__file__))
DEMO = os.path.join(HERE, "..", "..", "scenarios", "demo.toml")


CLOCK = time.thread_time


def clock_cost(samples: int = 5000) -> float:
    """What an interval between two CLOCK() calls holds of the calls' own
    cost: the median of `samples` empty intervals. It is taken off every
    timed step: a thread's CPU clock is a system call, on this machine's
    VM about 1 us (2 us under load), which at N = 10 is a good part of a
    step."""
    empty = []
    for _ in range(samples):
        t0 = CLOCK()
        empty.append(CLOCK() - t0)
    empty.sort()
    return empty[len(empty) // 2]


OVERHEAD = 0.0


def env_cost(env, actor, trials: int) -> tuple[float, int, int]:
    """Seconds in env.step, agent-steps and steps, over `trials` trials."""
    seconds, agent_steps, steps = 0.0, 0, 0
    for trial in range(trials):
        obs, _ = env.reset(seed=trial)
        while env.agents:
            actions = {a: actor(a, obs[a]) for a in env.agents}
            n = len(actions)
            t0 = CLOCK()
            obs, *_ = env.step(actions)
            seconds += CLOCK() - t0 - OVERHEAD
            agent_steps += n
            steps += 1
    return seconds, agent_steps, steps


def batch_cost(env, bids, trials: int) -> tuple[float, int]:
    """Seconds in env.step_batch and agent-steps, over `trials` trials."""
    seconds, agent_steps = 0.0, 0
    for trial in range(trials):
        _, present = env.reset_batch(seed=trial)
        while env.agents:
            bid, amount = bids()
            n = int(present.sum())
            t0 = CLOCK()
            _, _, _, _, present = env.step_batch(bid, amount)
            seconds += CLOCK() - t0 - OVERHEAD
            agent_steps += n
    return seconds, agent_steps


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--mechanism", default="regret-iterative")
    ap.add_argument("--sizes", default="10,100")
    ap.add_argument("--wall", action="store_true", help="wall-clock time instead of CPU time")
    args = ap.parse_args()
    global CLOCK, OVERHEAD
    if args.wall:
        CLOCK = time.perf_counter
    OVERHEAD = clock_cost()
    sc = Scenario.load(DEMO)
    clock = "wall-clock" if args.wall else "CPU"
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; {clock} time;"
        f" the clock's own {OVERHEAD * 1e9:.0f} ns taken off every timed step"
    )
    print(
        f"{'N':>4} {'mechanism':>17} {'simulator':>10} {'env.step':>10} {'ratio':>6}"
        f" {'kept':>6} {'ratio':>6}"
        f" {'step_batch':>11} {'ratio':>6} {'floor':>6} {'ratio':>6}   (ns per patient-step / agent-step)"
    )
    for n in map(int, args.sizes.split(",")):
        pop = sc.draw(0, patients=n)
        env = WardEnv(population=pop, mechanism=args.mechanism)
        actor = regret(env)
        env_cost(env, actor, 2)  # warm up
        s_env, steps_env, calls = env_cost(env, actor, args.trials)
        # The same with each agent's one observation array written in place.
        kept = WardEnv(population=pop, mechanism=args.mechanism, reuse_observations=True)
        kept_actor = regret(kept)
        env_cost(kept, kept_actor, 2)
        s_kept, steps_kept, _ = env_cost(kept, kept_actor, args.trials)
        bids = regret_batch(env)
        batch_cost(env, bids, 2)
        s_batch, steps_batch = batch_cost(env, bids, args.trials)
        # The simulator's trials are short: repeat them to time them well.
        reps = max(1, 20_000 // max(1, steps_env // args.trials))
        _aucmdp.simulator_cost(pop, args.mechanism, args.trials)
        wall, cpu, steps_sim = _aucmdp.simulator_cost(pop, args.mechanism, args.trials * reps)
        s_sim = wall if args.wall else cpu
        # The dicts and arrays a step returns, alone, for as many agents
        # as a step has on average (CPU time only).
        agents = max(1, round(steps_env / calls))
        per_floor = _aucmdp.protocol_floor(agents, env.observation_space(env.possible_agents[0]).shape[0], 20_000)
        per_env = s_env / steps_env
        per_kept = s_kept / steps_kept
        per_batch = s_batch / steps_batch
        per_sim = s_sim / steps_sim
        print(
            f"{n:>4} {args.mechanism:>17} {per_sim * 1e9:>10.0f} {per_env * 1e9:>10.0f} {per_env / per_sim:>6.2f}"
            f" {per_kept * 1e9:>6.0f} {per_kept / per_sim:>6.2f}"
            f" {per_batch * 1e9:>11.0f} {per_batch / per_sim:>6.2f}"
            f" {per_floor * 1e9:>6.0f} {per_floor / per_sim:>6.2f}"
        )


if __name__ == "__main__":
    main()
