#!/usr/bin/env python3
"""env.step's instructions per agent beside the Rust simulator's per
patient-step, counted by valgrind's callgrind (a count that does not
depend on what else the machine runs, where a time does).

- env.step (and, as "kept", with `reuse_observations=True`): actions
  recorded from the paper's regret bid
  (`aucmdp.policies.regret`) are replayed through `env.step`, counting
  only inside the extension's step (`--toggle-collect` on
  `WardCore::__pymethod_step__`: argument reading, the step and the
  returned dicts), divided by the agent-steps that went through it.
- the whole call: the same actions replayed through `WardEnv.step` (the
  Python method a caller calls, and the extension's step under it), each
  step's returned objects then let go and freed, as a loop that moves on
  to the next step frees the last one's: counting inside
  `collections.deque(map(env.step, steps), maxlen=0)`
  (`--toggle-collect` on `deque_extend`), divided by the agent-steps.
- the simulator: `_aucmdp.simulator_cost` at two trial counts, the
  difference divided by the patient-steps it adds (start-up cancels); it
  runs each trial twice, once recorded and once timed.
- the floor: `_aucmdp.protocol_floor` (the dicts and arrays a step returns,
  made as `env.step` makes them, alone) at two step counts, as many agents
  as a step has on average.

Needs valgrind and an extension built with its symbols: `pip install
./python --config-settings=build-args="--locked --strip false"`.

    python python/bench/step_instructions.py [--sizes 10,100] [--mechanisms a,b]
"""

from __future__ import annotations

import argparse
import collections
import gc
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
DEMO = os.path.join(HERE, "..", "..", "scenarios", "demo.toml")
MECHANISMS = "regret-iterative,regret-single,value-iterative,fcfs,sickest-first,regret-matching"


def replay(n: int, mechanism: str, trials: int, reuse: bool = False, whole: bool = False) -> None:
    """Records each trial's actions, then replays them (`whole`: through
    `WardEnv.step`, freeing what each step returns before the next);
    prints the agent-steps and steps of one pass, and the observation's
    length."""
    from aucmdp import Scenario
    from aucmdp.env import WardEnv
    from aucmdp.policies import regret

    env = WardEnv(
        population=Scenario.load(DEMO).draw(0, patients=n),
        mechanism=mechanism,
        reuse_observations=reuse,
    )
    actor = regret(env)
    plans = []
    for trial in range(trials):
        obs, _ = env.reset(seed=trial)
        steps = []
        while env.agents:
            # The recorded actions stay alive: a collection the step's own
            # allocations set off would scan them all, which a caller that
            # makes its actions as it goes does not pay. Frozen, the steps
            # before are left out of every collection; the objects of the
            # step under way (its actions here) are not.
            gc.freeze()
            actions = {a: actor(a, obs[a]) for a in env.agents}
            steps.append(actions)
            obs, *_ = env.step(actions)
        plans.append(steps)
    gc.freeze()
    agent_steps = 0
    # The recording's last observations let go, as a caller moving on would.
    obs = None
    for trial, steps in enumerate(plans):
        env.reset(seed=trial)
        if whole:
            # Nothing else here runs inside a deque's extend.
            collections.deque(map(env.step, steps), maxlen=0)
        else:
            for actions in steps:
                env.step(actions)
        agent_steps += sum(map(len, steps))
    length = env.observation_space(env.possible_agents[0]).shape[0]
    print("agent_steps", agent_steps, sum(map(len, plans)), length)


def simulate(n: int, mechanism: str, trials: int) -> None:
    from aucmdp import Scenario, _aucmdp

    pop = Scenario.load(DEMO).draw(0, patients=n)
    print("patient_steps", _aucmdp.simulator_cost(pop, mechanism, trials)[2])


def floor(agents: int, length: int, steps: int) -> None:
    import numpy  # noqa: F401  (imported before the count: the extension's numpy API needs it)

    from aucmdp import _aucmdp

    _aucmdp.protocol_floor(agents, length, steps)


def counted(args: list[str], toggle: str | None = None) -> tuple[int, list[str]]:
    """Instructions of this script run with `args` under callgrind, and
    its output's words."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/out"]
        if toggle:
            cmd.append(f"--toggle-collect={toggle}")
        out = subprocess.run(
            cmd + [sys.executable, os.path.abspath(__file__), *args],
            capture_output=True,
            text=True,
            check=True,
            # A fixed hash seed: the dicts probe alike in every run.
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"},
        )
    refs = re.search(r"I\s+refs:\s+([\d,]+)", out.stderr)
    if refs is None:
        sys.exit(f"no instruction count from callgrind:\n{out.stderr}")
    return int(refs.group(1).replace(",", "")), out.stdout.split()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,100")
    ap.add_argument("--mechanisms", default=MECHANISMS)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--mode", help=argparse.SUPPRESS)
    ap.add_argument("--arg", type=int, nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mode == "replay":
        return replay(args.arg[0], args.mechanisms, args.arg[1], bool(args.arg[2]))
    if args.mode == "whole":
        return replay(args.arg[0], args.mechanisms, args.arg[1], whole=True)
    if args.mode == "simulate":
        return simulate(args.arg[0], args.mechanisms, args.arg[1])
    if args.mode == "floor":
        return floor(*args.arg)
    print(
        f"{'N':>4} {'mechanism':>17} {'simulator':>10} {'env.step':>9} {'ratio':>6}"
        f" {'kept':>6} {'ratio':>6} {'whole':>6} {'ratio':>6} {'floor':>6} {'ratio':>6}"
        "   (instructions per patient-step / agent-step)"
    )
    for n in map(int, args.sizes.split(",")):
        for m in args.mechanisms.split(","):
            per_env = []
            for reuse in (0, 1):
                ir, words = counted(
                    ["--mode", "replay", "--mechanisms", m, "--arg", str(n), str(args.trials), str(reuse)],
                    toggle="*__pymethod_step__*",
                )
                agent_steps, steps, length = int(words[1]), int(words[2]), int(words[3])
                # The recording pass goes through env.step too: twice the steps.
                per_env.append(ir / (2 * agent_steps))
            per_env, per_kept = per_env
            ir, words = counted(
                ["--mode", "whole", "--mechanisms", m, "--arg", str(n), str(args.trials)],
                toggle="deque_extend",
            )
            per_whole = ir / int(words[1])
            runs = []
            for trials in (args.trials, 3 * args.trials):
                ir, words = counted(["--mode", "simulate", "--mechanisms", m, "--arg", str(n), str(trials)])
                runs.append((ir, int(words[1])))
            # simulator_cost runs each trial twice (recorded, then timed).
            per_sim = (runs[1][0] - runs[0][0]) / (2 * (runs[1][1] - runs[0][1]))
            agents = max(1, round(agent_steps / steps))
            floors = []
            for reps in (1000, 3000):
                ir, _ = counted(["--mode", "floor", "--arg", str(agents), str(length), str(reps)], toggle="*protocol_floor*")
                floors.append(ir)
            per_floor = (floors[1] - floors[0]) / (agents * 2000)
            print(
                f"{n:>4} {m:>17} {per_sim:>10,.0f} {per_env:>9,.0f} {per_env / per_sim:>6.2f}"
                f" {per_kept:>6,.0f} {per_kept / per_sim:>6.2f}"
                f" {per_whole:>6,.0f} {per_whole / per_sim:>6.2f}"
                f" {per_floor:>6,.0f} {per_floor / per_sim:>6.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
