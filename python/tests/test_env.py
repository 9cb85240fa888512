"""The PettingZoo ward: PettingZoo's own tests, and actors playing the
paper's bid give `scenario simulate`'s rewards and allocations to the bit,
for every bid mechanism."""

from __future__ import annotations

import json
import random
import sys
import warnings
import weakref

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import aucmdp
from aucmdp.env import WardEnv
from aucmdp.policies import nobid, play, regret, regret_batch
from conftest import DATA, rel
from test_api import BIDS, bits

DEMO = "scenarios/demo.toml"
BEYOND = "tests/data/ward-beyond.toml"
CALIBRATED = rel(DATA / "calibrated.toml")
# Named conditions of 2 to 5 resources, copies, durations, Poisson arrivals.
EMERGENCY = "scenarios/setup-j.toml"


def run_by_hand(env, actor, trial):
    """One trial stepped by hand: each agent's rewards summed in step
    order, and the grants its infos report."""
    obs, infos = env.reset(seed=trial)
    assert set(obs) == set(env.agents) == set(infos)
    totals = dict.fromkeys(env.possible_agents, 0.0)
    grants = []
    done = set()
    while env.agents:
        t = env.step_index
        for a in env.agents:
            assert a in obs
        # Every observation given, the last of an agent that left too.
        for a in obs:
            assert env.observation_space(a).contains(obs[a]), (a, obs[a])
        actions = {a: actor(a, obs[a]) for a in env.agents}
        for a, act in actions.items():
            assert env.action_space(a).contains(act)
        acting = list(env.agents)
        obs, rew, term, trunc, infos = env.step(actions)
        for a in acting:
            totals[a] += rew[a]
            # "granted" is there exactly when something was.
            assert set(infos[a]) <= {"granted"}, infos[a]
            if "granted" in infos[a]:
                grants.append([t, env.possible_agents.index(a), infos[a]["granted"]])
            if term[a] or trunc[a]:
                done.add(a)
                assert a not in env.agents
        assert not done & set(env.agents)
    assert env.finished
    assert all(env.observation_space(a).contains(obs[a]) for a in obs), obs
    return [totals[a] for a in env.possible_agents], grants


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("file,patients", [(DEMO, 10), (BEYOND, 7), (CALIBRATED, 4), (EMERGENCY, 10)])
def test_the_papers_bid_gives_the_simulators_trial(cli, file, patients, mechanism):
    for draw in [0, 1] if file == DEMO else [0]:
        env = WardEnv(file, patients=patients, draw=draw, mechanism=mechanism)
        actor = regret(env)
        for trial in [0, 1]:
            want = cli.json("simulate", file, "--patients", patients, "--mechanism", mechanism, "--draw", draw, "--trial", trial)
            rewards, grants = run_by_hand(env, actor, trial)
            assert [r.hex() for r in rewards] == [float(r).hex() for r in want["rewards"]]
            assert grants == want["allocations"]
            assert bits(env.document()) == bits(want)
            # And once more through the helper, from the same env.
            assert bits(play(env, actor, seed=trial)) == bits(want)


# The belief modes whose policies move during a trial: learners from the
# market totals of the agents' own bids, prices re-solved every step.
MOVING = [("scenarios/beliefs-a.toml", 5, "learned"), ("scenarios/priced-a.toml", 4, "priced")]


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("file,patients,beliefs", MOVING)
def test_moving_beliefs_give_the_simulators_trial(cli, file, patients, beliefs, mechanism):
    env = WardEnv(file, patients=patients, beliefs=beliefs, mechanism=mechanism)
    actor = regret(env)
    for trial in [0, 1]:
        want = cli.json(
            "simulate", file, "--patients", patients, "--beliefs", beliefs,
            "--mechanism", mechanism, "--draw", 0, "--trial", trial,
        )
        rewards, grants = run_by_hand(env, actor, trial)
        assert [r.hex() for r in rewards] == [float(r).hex() for r in want["rewards"]]
        assert grants == want["allocations"]
        assert bits(env.document()) == bits(want)
        # The batch path reads the same moving policies.
        bids = regret_batch(env)
        env.reset_batch(seed=trial)
        while env.agents:
            env.step_batch(*bids())
        assert bits(env.document()) == bits(want)


@pytest.mark.parametrize("file,patients,beliefs", MOVING)
def test_a_moving_policy_is_the_one_planned_with_now(file, patients, beliefs):
    env = WardEnv(file, patients=patients, beliefs=beliefs, mechanism="regret-iterative")
    obs, _ = env.reset(seed=0)
    first = {a: env.policy(a) for a in env.agents}
    # The same object until the policy changes.
    assert all(env.policy(a) is first[a] for a in env.agents)
    prices = env.prices()
    assert (prices is None) == (beliefs != "priced")
    changed = False
    actor = regret(env)
    while env.agents:
        changed |= any(env.policy(a) is not first[a] for a in env.agents if a in first)
        obs, *_ = env.step({a: actor(a, obs[a]) for a in env.agents})
    assert changed, "the policies never moved"
    if beliefs == "priced":
        start, table = env.prices()
        assert start > 0 and table.shape[1] == env.n_resources and (table >= 0).all()
    # A reset starts again from the draw's own policies and prices.
    env.reset(seed=0)
    again = {a: env.policy(a) for a in env.agents}
    assert all(
        (again[a].value == first[a].value)[~np.isnan(first[a].value)].all() for a in again
    )


def test_a_trial_past_the_files_count_is_a_trial_of_the_simulator():
    pop = aucmdp.Scenario.load(DEMO).draw(0, patients=10)
    env = WardEnv(population=pop, mechanism="regret-single")
    assert bits(play(env, regret(env), seed=42)) == bits(pop.simulate("regret-single", 42))


@pytest.mark.parametrize("file,patients", [(DEMO, 10), (BEYOND, 7), (EMERGENCY, 10)])
@pytest.mark.parametrize("mechanism", ["regret-iterative", "sickest-first"])
@pytest.mark.parametrize("model", [False, True])
def test_pettingzoos_parallel_api_test(file, patients, mechanism, model):
    env = WardEnv(file, patients=patients, mechanism=mechanism, model=model)
    parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("file,patients", [(DEMO, 10), (BEYOND, 7), (EMERGENCY, 10)])
def test_pettingzoos_parallel_seed_test(file, patients):
    parallel_seed_test(lambda: WardEnv(file, patients=patients, mechanism="regret-iterative"))


@pytest.mark.parametrize("file,patients,beliefs", MOVING)
def test_pettingzoos_tests_under_moving_beliefs(file, patients, beliefs):
    parallel_api_test(WardEnv(file, patients=patients, beliefs=beliefs), num_cycles=1000)
    parallel_seed_test(lambda: WardEnv(file, patients=patients, beliefs=beliefs))


@pytest.mark.parametrize("file,patients,mechanism", [(DEMO, 100, "fcfs"), (DEMO, 10, "regret-iterative"), (EMERGENCY, 30, "sickest-first")])
def test_a_steps_dicts_hold_its_agents_in_one_order(file, patients, mechanism):
    """Every step's five dicts list the same agents in one order: those
    that took part, in `agents`' order, then the new arrivals by index;
    each value is the agent's own (an array of its own, a new info dict) and
    outlives the step unchanged."""
    env = WardEnv(file, patients=patients, mechanism=mechanism)
    actor = regret(env)
    index = {a: i for i, a in enumerate(env.possible_agents)}
    changes = 0
    for trial in range(3):
        obs, _ = env.reset(seed=trial)
        kept = []
        while env.agents:
            acting = list(env.agents)
            obs, rew, term, trunc, infos = env.step({a: actor(a, obs[a]) for a in acting})
            arrivals = sorted((a for a in env.agents if a not in acting), key=index.get)
            want = acting + arrivals
            assert [list(d) for d in (obs, rew, term, trunc, infos)] == [want] * 5
            changes += list(env.agents) != acting
            assert len({id(obs[a]) for a in want}) == len({id(infos[a]) for a in want}) == len(want)
            for a in arrivals:
                assert rew[a] == 0.0 and not term[a] and not trunc[a] and infos[a] == {}
            kept.append((obs, {a: o.copy() for a, o in obs.items()}, infos, {a: dict(i) for a, i in infos.items()}))
            # One agent's info is its own: no other agent's shows a change.
            first, *others = want
            infos[first]["mine"] = True
            assert not any("mine" in infos[a] for a in others)
            del infos[first]["mine"]
        for obs, copies, infos, info_copies in kept:
            assert all(np.array_equal(obs[a], copies[a]) for a in obs)
            assert infos == info_copies
    # Agents came and went: the dicts' keys changed between steps.
    assert changes > 0


def test_agents_arrive_and_leave_as_their_patients_do():
    env = WardEnv(BEYOND, patients=7, mechanism="regret-iterative")
    arrivals = env.population.arrivals
    obs, _ = env.reset(seed=0)
    seen = {}
    actor = regret(env)
    while env.agents:
        for a in env.agents:
            seen.setdefault(a, env.step_index)
            # Its own step counts from its arrival.
            assert obs[a][env.layout["step"]][0] == env.step_index - arrivals[env.possible_agents.index(a)]
        obs, *_ = env.step({a: actor(a, obs[a]) for a in env.agents})
    assert [seen[a] for a in env.possible_agents] == arrivals


def test_the_model_in_the_observation_is_the_patients_own():
    env = WardEnv(DEMO, patients=10, mechanism="fcfs", model=True)
    obs, _ = env.reset(seed=0)
    lay = env.layout
    for i, a in enumerate(env.possible_agents):
        model = env.population.model(i)
        o = obs[a]
        assert o[lay["pathway"]].tolist() == model["pathway"]
        assert o[lay["criticality"]][0] == model["criticality"]
        # agent::Category::ALL's order.
        weights = [model["health_model"][c] for c in ["all_had", "all_had_or_have", "all_need", "partial"]]
        assert o[lay["health_model"]].tolist() == [x for row in weights for x in row]


def test_nobody_bidding_grants_nothing_in_the_auctions():
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    doc = play(env, nobid(env), seed=0)
    assert doc["allocations"] == []


def test_bad_actions_and_mechanisms_are_refused():
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    env.reset(seed=0)
    m = env.n_resources
    with pytest.raises(aucmdp.Error, match="no agent is named"):
        env.step({"patient_99": None})
    with pytest.raises(aucmdp.Error, match="one entry per resource"):
        env.step({"patient_0": {"bid": np.ones(m + 1, np.int8), "amount": np.zeros(m + 1)}})
    with pytest.raises(aucmdp.Error, match="not a finite number"):
        env.step({"patient_0": {"bid": np.ones(m, np.int8), "amount": np.full(m, np.inf)}})
    with pytest.raises(aucmdp.Error, match="centralised planner"):
        WardEnv(DEMO, patients=10, mechanism="uct")
    with pytest.raises(aucmdp.Error, match="unknown mechanism"):
        WardEnv(DEMO, patients=10, mechanism="nope")


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("file,patients", [(DEMO, 10), (BEYOND, 7), (EMERGENCY, 10)])
def test_the_batch_path_is_the_same_trial(cli, file, patients, mechanism):
    env = WardEnv(file, patients=patients, mechanism=mechanism)
    bids = regret_batch(env)
    actor = regret(env)
    for trial in [0, 1]:
        want = cli.json("simulate", file, "--patients", patients, "--mechanism", mechanism, "--draw", 0, "--trial", trial)
        obs, present = env.reset_batch(seed=trial)
        totals = np.zeros(patients)
        while env.agents:
            assert [env.possible_agents[i] for i in np.flatnonzero(present)] == env.agents
            bid, amount = bids()
            # The batch bids are the per-agent actor's, from each agent's
            # own observation.
            for a in env.agents:
                i = env.possible_agents.index(a)
                act = actor(a, obs[i])
                assert (act["bid"] == bid[i]).all() and (act["amount"] == amount[i]).all()
            obs, rew, term, trunc, present = env.step_batch(bid, amount)
            totals += rew
        assert bits(env.document()) == bits(want)
        assert [float(x).hex() for x in totals] == [float(r).hex() for r in want["rewards"]]


def test_actions_in_any_layout_are_read_alike():
    """Unaligned, strided, other-typed and list actions bid as the plain
    arrays do (the fast path reads only aligned, contiguous arrays in
    place; the rest element by element)."""
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    actor = regret(env)

    def unaligned(a):
        buf = np.zeros(a.nbytes + 1, np.uint8)
        out = np.frombuffer(buf.data, dtype=a.dtype, count=a.size, offset=1)
        out[:] = a
        assert not out.flags.aligned or a.dtype.itemsize == 1
        return out

    layouts = [
        lambda act: act,
        lambda act: {"bid": unaligned(act["bid"].astype(np.int64)), "amount": unaligned(act["amount"])},
        lambda act: {"bid": np.repeat(act["bid"], 2)[::2], "amount": np.repeat(act["amount"], 2)[::2]},
        lambda act: {"bid": act["bid"].astype(bool), "amount": act["amount"].astype(">f8")},
        lambda act: {"bid": act["bid"].tolist(), "amount": act["amount"].tolist()},
    ]
    docs = []
    for layout in layouts:
        obs, _ = env.reset(seed=3)
        while env.agents:
            obs, *_ = env.step({a: layout(actor(a, obs[a])) for a in env.agents})
        docs.append(bits(env.document()))
    assert all(d == docs[0] for d in docs)


def test_a_refused_step_leaves_the_trial_as_it_was():
    """A step refused (an amount that is not finite) changes nothing: the
    same agents take part, and the trial goes on as if it had not been
    tried."""
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    actor = regret(env)
    m = env.n_resources
    obs, _ = env.reset(seed=2)
    before = list(env.agents)
    with pytest.raises(aucmdp.Error, match="not a finite number"):
        env.step({before[0]: {"bid": np.ones(m, np.int8), "amount": np.full(m, np.nan)}})
    assert env.agents == before and env.step_index == 0
    while env.agents:
        obs, *_ = env.step({a: actor(a, obs[a]) for a in env.agents})
    fresh = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    assert bits(env.document()) == bits(play(fresh, regret(fresh), seed=2))



def test_actions_changed_while_they_are_read_are_refused():
    """An action whose reading runs Python code that takes an agent out of
    the actions dict is refused, and the step is not taken: the dict the
    step read is not the one it was given."""
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    actor = regret(env)
    m = env.n_resources
    obs, _ = env.reset(seed=2)
    before = list(env.agents)
    actions = {a: actor(a, obs[a]) for a in before}

    class Sneaky:
        """A sequence of amounts whose reading takes the last agent out."""

        def __len__(self):
            return m

        def __getitem__(self, i):
            if not 0 <= i < m:
                raise IndexError(i)
            return 0.0

        def __iter__(self):
            actions.pop(before[-1], None)
            return iter([0.0] * m)

    actions[before[0]] = {"bid": np.ones(m, np.int8), "amount": Sneaky()}
    with pytest.raises(aucmdp.Error, match="actions: the dict changed size while it was read"):
        env.step(actions)
    assert env.agents == before and env.step_index == 0
    while env.agents:
        obs, *_ = env.step({a: actor(a, obs[a]) for a in env.agents})
    fresh = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    assert bits(env.document()) == bits(play(fresh, regret(fresh), seed=2))


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("file,patients", [(DEMO, 30), (EMERGENCY, 10), (CALIBRATED, 4)])
def test_kept_observations_are_the_same_trial_in_one_array_per_agent(cli, file, patients, mechanism):
    """With `reuse_observations=True` every step gives each agent the same
    array, written in place, whose values are those of a new array's
    without it; the trial is `scenario simulate`'s."""
    kept = WardEnv(file, patients=patients, mechanism=mechanism, reuse_observations=True)
    fresh = WardEnv(file, patients=patients, mechanism=mechanism)
    actor = regret(fresh)
    for trial in [0, 1]:
        obs, _ = kept.reset(seed=trial)
        want, _ = fresh.reset(seed=trial)
        arrays = {}
        while fresh.agents:
            assert list(obs) == list(want)
            for a in want:
                assert arrays.setdefault(a, obs[a]) is obs[a]
                assert obs[a].tobytes() == want[a].tobytes()
                assert kept.observation_space(a).contains(obs[a])
            actions = {a: actor(a, want[a]) for a in fresh.agents}
            obs, rew, term, trunc, infos = kept.step(actions)
            want, *rest = fresh.step(actions)
            assert [rew, term, trunc, infos] == rest
            assert kept.agents == fresh.agents
        assert kept.finished
        doc = cli.json("simulate", file, "--patients", patients, "--mechanism", mechanism, "--draw", 0, "--trial", trial)
        assert bits(kept.document()) == bits(doc)
    # A new reset writes into the same arrays.
    obs, _ = kept.reset(seed=0)
    assert all(obs[a] is arrays[a] for a in obs)


@pytest.mark.parametrize("file,patients", [(DEMO, 10), (EMERGENCY, 10)])
def test_pettingzoos_tests_with_kept_observations(file, patients):
    parallel_api_test(WardEnv(file, patients=patients, reuse_observations=True), num_cycles=1000)
    parallel_seed_test(lambda: WardEnv(file, patients=patients, reuse_observations=True))


class Name(str):
    """An agent's name as a str subclass: equal to, and hashed as, the
    name."""


class Keys(dict):
    """An action as a dict subclass."""


def test_actions_keyed_in_any_way_are_read_alike():
    """Agent names and action keys that are not the env's own objects (str
    subclasses, strings made at run time, not interned), action dicts of
    a subclass or with more items, and actions in another order than the
    agents' bid as the plain dict does."""
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    actor = regret(env)
    bid, amount = "".join(["b", "id"]), json.loads('"amount"')
    assert bid is not sys.intern(bid) and amount is not sys.intern(amount)
    spellings = [
        lambda actions: actions,
        lambda actions: {Name(a): act for a, act in actions.items()},
        lambda actions: {"".join(a): act for a, act in actions.items()},
        lambda actions: dict(reversed(list(actions.items()))),
        lambda actions: {a: {bid: act["bid"], amount: act["amount"]} for a, act in actions.items()},
        lambda actions: {a: Keys(act) for a, act in actions.items()},
        lambda actions: {a: {"w": 1, "x": 2, "amount": act["amount"], "y": 3, "bid": act["bid"], "z": 4} for a, act in actions.items()},
    ]
    docs = []
    for spell in spellings:
        obs, _ = env.reset(seed=3)
        while env.agents:
            obs, *_ = env.step(spell({a: actor(a, obs[a]) for a in env.agents}))
        docs.append(bits(env.document()))
    assert all(d == docs[0] for d in docs)


def test_two_actions_for_one_agent_are_refused():
    """Two keys naming one agent (a str subclass with a hash of its own)
    would have it bid twice: the step is refused and not taken."""

    class Odd(str):
        def __hash__(self):
            return 1

    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
    actor = regret(env)
    obs, _ = env.reset(seed=2)
    before = list(env.agents)
    actions = {a: actor(a, obs[a]) for a in before}
    actions[Odd(before[0])] = actions[before[0]]
    assert len(actions) == len(before) + 1
    with pytest.raises(aucmdp.Error, match=f"actions: {before[0]} is given an action more than once"):
        env.step(actions)
    assert env.agents == before and env.step_index == 0


def test_kept_observations_resized_from_python_are_refused():
    """numpy lets Python resize the kept arrays' base (without its
    reference check): the ward then refuses to write them, with an error,
    rather than writing where they no longer are."""
    env = WardEnv(DEMO, patients=10, reuse_observations=True)
    obs, _ = env.reset(seed=0)
    before = list(env.agents)
    next(iter(obs.values())).base.resize((1, 1), refcheck=False)
    # The views now point where the base was: nothing reads them here.
    del obs
    for call in [lambda: env.step({}), lambda: env.reset(seed=1)]:
        with pytest.raises(aucmdp.Error, match="reuse_observations: the observations' arrays were resized"):
            call()
        assert env.agents == before and env.step_index == 0 and env.trial == 0


def held_bytes(thing):
    """What `thing` (an array, a view, a memoryview or a dict of arrays)
    holds, as bytes."""
    if isinstance(thing, dict):
        return {a: o.tobytes() for a, o in thing.items()}
    return bytes(memoryview(thing))


def assert_observations(obs, want):
    """`obs` has `want`'s values, each in an array of its own, as new."""
    assert list(obs) == list(want)
    assert len({id(o) for o in obs.values()}) == len(obs)
    for a, o in obs.items():
        assert type(o) is np.ndarray and o.dtype == np.float64 and o.shape == want[a].shape
        assert o.flags.writeable and o.flags.c_contiguous and o.base is None
        assert o.tobytes() == want[a].tobytes(), a


# Ways a caller holds on to what a step gave: each stops the array from
# being written again while it is held.
HOLDS = [
    lambda obs, a: obs[a],
    lambda obs, a: obs[a][1:],
    lambda obs, a: memoryview(obs[a]),
    lambda obs, a: obs[a].reshape(1, -1),
    lambda obs, a: obs,
]


@pytest.mark.parametrize("file,patients,mechanism", [(DEMO, 30, "regret-iterative"), (EMERGENCY, 10, "fcfs"), (BEYOND, 7, "sickest-first")])
def test_observations_let_go_are_written_again_and_those_held_never_change(file, patients, mechanism):
    """By default an observation's array is written again only once
    nothing outside holds it: whatever a caller keeps (the array, a view
    or a memoryview of it, the step's whole dict) never changes, and every
    observation has the values the kept env gives, in an array as new."""
    env = WardEnv(file, patients=patients, mechanism=mechanism)
    ref = WardEnv(file, patients=patients, mechanism=mechanism, reuse_observations=True)
    actor = regret(ref)
    rng = random.Random(f"{file}{patients}{mechanism}")
    held = []
    for trial in range(3):
        obs, _ = env.reset(seed=trial)
        want, _ = ref.reset(seed=trial)
        while True:
            assert_observations(obs, want)
            for a in obs:
                if rng.random() < 0.15:
                    thing = rng.choice(HOLDS)(obs, a)
                    held.append((thing, held_bytes(thing)))
            if not ref.agents:
                break
            actions = {a: actor(a, want[a]) for a in ref.agents}
            obs, *rest = env.step(actions)
            want, *want_rest = ref.step(actions)
            assert rest == want_rest
            for thing, then in held:
                assert held_bytes(thing) == then
            # Some are let go, and may then be written again.
            held = [h for h in held if rng.random() < 0.7]
        assert bits(env.document()) == bits(ref.document())
    reused, made = env._core.observation_arrays
    # Both happened: arrays were written again, and new ones made where
    # the old ones were held.
    assert reused > 0 and made > 0, (reused, made)
    assert ref._core.observation_arrays == (0, 0)


def _read_only(o):
    o.flags.writeable = False


def _reshaped(o):
    o.shape = (1, o.size)


def _resized(o):
    o.resize(o.size * 64, refcheck=False)


def _shrunk(o):
    # Its data may stay where it was: only its length tells.
    o.resize(o.size // 2, refcheck=False)


def _moved(o):
    # Back to its length, its data moved: only where the data is tells.
    size = o.size
    o.resize(size * 64, refcheck=False)
    o.resize(size, refcheck=False)


def _column(o):
    o.shape = (o.size, 1)


def _recast(o):
    o.dtype = np.int64


WEAK = []


def _weakly_referenced(o):
    WEAK.append(weakref.ref(o))


@pytest.mark.parametrize("change", [_read_only, _reshaped, _resized, _shrunk, _moved, _column, _recast, _weakly_referenced])
def test_an_observation_changed_by_its_holder_is_not_written_again(change):
    """An array its holder made read-only, reshaped, resized (longer,
    shorter, or back to its length elsewhere), recast to another dtype or
    referenced weakly, then let go, is
    not written again: its agent's next observations are in new arrays as
    new, with the right values; exactly one more array is made than in
    the same trial untouched."""
    def trial(touch):
        env = WardEnv(DEMO, patients=10, mechanism="regret-iterative")
        ref = WardEnv(DEMO, patients=10, mechanism="regret-iterative", reuse_observations=True)
        actor = regret(ref)
        obs, _ = env.reset(seed=0)
        want, _ = ref.reset(seed=0)
        # The first agent of step 0 stays long enough to be given its
        # array of step 0 again.
        a = env.agents[0]
        if touch:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                change(obs[a])
        obs = None
        steps = 0
        while ref.agents:
            actions = {b: actor(b, want[b]) for b in ref.agents}
            obs, *_ = env.step(actions)
            want, *_ = ref.step(actions)
            assert_observations(obs, want)
            steps += a in obs
        assert steps >= 2
        return env._core.observation_arrays

    untouched, touched = trial(False), trial(True)
    assert touched[1] == untouched[1] + 1, (untouched, touched)
    assert touched[0] == untouched[0] - 1
    WEAK.clear()


@pytest.mark.parametrize("reuse", [False, True])
def test_batch_calls_and_observe_mixed_with_steps_leave_given_arrays_alone(cli, reuse):
    """`step_batch` and `observe` between steps return new arrays and
    write none that `step` or `reset` gave: by default those never change;
    kept ones hold the last `step`'s values until the next `step` or
    `reset` writes them. The trial is `scenario simulate`'s."""
    env = WardEnv(DEMO, patients=10, mechanism="regret-iterative", reuse_observations=reuse)
    bids = regret_batch(env)
    for trial in [0, 1]:
        want = cli.json("simulate", DEMO, "--patients", 10, "--mechanism", "regret-iterative", "--draw", 0, "--trial", trial)
        obs, _ = env.reset(seed=trial)
        given = [(obs, {a: o.tobytes() for a, o in obs.items()})]
        batched = 0
        while env.agents:
            bid, amount = bids()
            if env.step_index % 3 == 1:
                batch, *_ = env.step_batch(bid, amount)
                batched += 1
                for a in env.agents:
                    now = env.observe(a)
                    assert now.tobytes() == batch[env.possible_agents.index(a)].tobytes()
                    assert all(now is not d[a] for d, _ in given if a in d)
            else:
                actions = {a: {"bid": bid[i], "amount": amount[i]} for i, a in enumerate(env.possible_agents) if a in env.agents}
                obs, *_ = env.step(actions)
                for a, o in obs.items():
                    assert o.tobytes() == env.observe(a).tobytes()
                given.append((obs, {a: o.tobytes() for a, o in obs.items()}))
            # Every array given keeps its bytes (kept ones: only those of
            # the last step, which later steps overwrite).
            held = given[-1:] if reuse else given
            for d, then in held:
                assert {a: o.tobytes() for a, o in d.items()} == then
        assert batched > 0
        assert bits(env.document()) == bits(want)
