"""Each result of the Python API against the command line's for the same
input: the same document, and for bad input the same one-line error."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import aucmdp
from conftest import DATA, rel

DEMO = "scenarios/demo.toml"
BEYOND = "tests/data/ward-beyond.toml"
TINY = rel(DATA / "tiny.toml")
CALIBRATED = rel(DATA / "calibrated.toml")
BIDS = ["regret-iterative", "regret-single", "value-iterative", "fcfs", "sickest-first", "regret-matching"]


def bits(doc):
    """A document with every float as its bits, so that equality is to the bit."""
    if isinstance(doc, float):
        return ("float", doc.hex())
    if isinstance(doc, dict):
        return {k: bits(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [bits(v) for v in doc]
    return doc


def test_the_error_is_a_value_error_with_the_command_lines_message(cli):
    want = cli.error("simulate", "no/such.toml", "--patients", "3", "--mechanism", "fcfs", "--draw", "0", "--trial", "0")
    with pytest.raises(aucmdp.Error) as e:
        aucmdp.Scenario.load("no/such.toml")
    assert isinstance(e.value, ValueError)
    assert str(e.value) == want


@pytest.mark.parametrize(
    "args",
    [
        dict(patients=10, mechanism="no-such", draw=0, trial=0),
        dict(patients=10, mechanism="fcfs", draw=2, trial=0),
        dict(patients=10, mechanism="fcfs", draw=0, trial=5),
        dict(patients=0, mechanism="fcfs", draw=0, trial=0),
        dict(patients=10, mechanism="fcfs", draw=0, trial=0, resources=2),
        dict(patients=10, mechanism="fcfs", draw=0, trial=0, rate=0.5),
        dict(patients=10, mechanism="fcfs", draw=0, trial=0, beliefs="nonsense"),
    ],
)
def test_simulate_refuses_what_the_command_line_refuses(cli, args):
    flags = []
    for k, v in args.items():
        flags += ["--" + k.replace("_", "-"), str(v)]
    want = cli.error("simulate", DEMO, *flags)
    with pytest.raises(aucmdp.Error) as e:
        aucmdp.simulate(DEMO, **args)
    assert str(e.value) == want


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("file,patients", [(DEMO, 10), (BEYOND, 7), (CALIBRATED, 4), ("scenarios/setup-j.toml", 10)])
def test_simulate_is_the_command_lines(cli, file, patients, mechanism):
    for draw, trial in [(0, 0), (0, 1)]:
        want = cli.json("simulate", file, "--patients", patients, "--mechanism", mechanism, "--draw", draw, "--trial", trial)
        got = aucmdp.simulate(file, patients=patients, mechanism=mechanism, draw=draw, trial=trial)
        assert bits(got) == bits(want)
        # A population drawn once runs the same trial.
        pop = aucmdp.Scenario.load(file).draw(draw, patients=patients)
        assert bits(pop.simulate(mechanism, trial)) == bits(want)


def test_simulate_runs_uct_as_the_command_line_does(cli):
    file = "scenarios/uct-a-small.toml"
    want = cli.json("simulate", file, "--patients", 2, "--mechanism", "uct", "--draw", 0, "--trial", 0)
    got = aucmdp.simulate(file, patients=2, mechanism="uct", draw=0, trial=0)
    assert bits(got) == bits(want)


@pytest.mark.parametrize("file,patients,patient", [(DEMO, 10, 0), (DEMO, 10, 7), (BEYOND, 7, 3), (CALIBRATED, 4, 1)])
def test_inspect_is_the_command_lines(cli, file, patients, patient):
    want = cli.json("inspect", file, "--patients", patients, "--draw", 0, "--patient", patient)
    got = aucmdp.inspect(file, patients=patients, draw=0, patient=patient)
    assert bits(got) == bits(want)
    pop = aucmdp.Scenario.load(file).draw(0, patients=patients)
    assert bits(pop.inspect(patient)) == bits(want)
    model = pop.model(patient)
    assert "states" not in model and model["pathway"] == want["pathway"]


def test_inspect_refuses_a_patient_out_of_range(cli):
    want = cli.error("inspect", DEMO, "--patients", 10, "--draw", 0, "--patient", 10)
    with pytest.raises(aucmdp.Error) as e:
        aucmdp.inspect(DEMO, patients=10, draw=0, patient=10)
    assert str(e.value) == want


def _state_index(solution, entry):
    key = {"had": entry["had"], "have": entry["have"]}
    return solution.states.index(key)


@pytest.mark.parametrize("file,patients,patient", [(DEMO, 10, 2), (CALIBRATED, 4, 0)])
def test_the_arrays_hold_inspects_numbers_on_the_papers_pathway(cli, file, patients, patient):
    doc = cli.json("inspect", file, "--patients", patients, "--draw", 0, "--patient", patient)
    sol = aucmdp.Scenario.load(file).draw(0, patients=patients).solve(patient)
    assert sol.chain
    value, regret, q = sol.arrays()
    k = len(doc["pathway"])
    assert value.shape == (doc["horizon"], 3, 2 * k + 1) == regret.shape == q.shape
    health = {"healthy": 0, "sick": 1, "critical": 2}
    listed = np.zeros(value.shape, bool)
    for e in doc["states"]:
        s = _state_index(sol, e)
        # The paper's index: had + have * (K + 1).
        assert s == e["had"] + e["have"] * (k + 1)
        cell = (e["t"], health[e["health"]], s)
        listed[cell] = True
        assert value[cell].hex() == float(e["value"]).hex()
        for arr, key in [(regret, "regret"), (q, "bid_value")]:
            if e[key] is None:
                assert math.isnan(arr[cell])
            else:
                assert arr[cell].hex() == float(e[key]).hex()
    # What inspect does not list is NaN.
    assert np.isnan(value[~listed]).all()


def test_the_arrays_hold_inspects_bids_beyond_the_papers_pathway(cli):
    doc = cli.json("inspect", BEYOND, "--patients", 7, "--draw", 0, "--patient", 4)
    pop = aucmdp.Scenario.load(BEYOND).draw(0, patients=7)
    sol = pop.solve(4)
    assert not sol.chain
    value, regret, q = sol.arrays()
    k = len(doc["pathway"])
    assert regret.shape == value.shape + (k,)
    health = {"healthy": 0, "sick": 1, "critical": 2}
    seen = 0
    for e in doc["states"]:
        s = _state_index(sol, e)
        cell = (e["t"], health[e["health"]], s)
        assert value[cell].hex() == float(e["value"]).hex()
        listed = {b["resource"]: b["regret"] for b in e["bids"]}
        for j, r in enumerate(doc["pathway"]):
            if r in listed:
                seen += 1
                assert regret[cell + (j,)].hex() == float(listed[r]).hex()
                assert not math.isnan(q[cell + (j,)])
            else:
                assert math.isnan(regret[cell + (j,)])
    assert seen > 0


MATRICES = [
    {"bids": [[7, 8, 9, 10], [1, 3, None, 7], [None, 2, 6, 1]]},
    {"bids": [[1, None], [1, 2], [3, 3]], "attributes": [
        {"health": "critical", "criticality": 1.5},
        {"health": "sick", "criticality": 1.0},
        {"health": "critical", "criticality": 2.0},
    ]},
]


@pytest.mark.parametrize("mechanism", BIDS)
@pytest.mark.parametrize("matrix", range(len(MATRICES)))
def test_allocate_is_the_command_lines(cli, tmp_path, mechanism, matrix):
    path = tmp_path / "bids.json"
    path.write_text(json.dumps(MATRICES[matrix]))
    out = cli.run("allocate", "--mechanism", mechanism, path, "--json")
    if out.returncode != 0:
        want = out.stderr.strip().splitlines()[-1][len("error: "):]
        with pytest.raises(aucmdp.Error) as e:
            aucmdp.allocate(mechanism, str(path))
        assert str(e.value) == want
        return
    want = json.loads(out.stdout)
    assert bits(aucmdp.allocate(mechanism, str(path))) == bits(want)
    # The matrix itself, as a dict, as rows and as an array with NaN.
    assert bits(aucmdp.allocate(mechanism, MATRICES[matrix])) == bits(want)
    if "attributes" not in MATRICES[matrix]:
        rows = MATRICES[matrix]["bids"]
        assert bits(aucmdp.allocate(mechanism, rows)) == bits(want)
        arr = np.array([[np.nan if x is None else x for x in r] for r in rows])
        assert bits(aucmdp.allocate(mechanism, arr)) == bits(want)


@pytest.mark.parametrize(
    "mechanism,text",
    [
        ("fcfs", '{"bids": []}'),
        ("fcfs", '{"bids": [[1, 2], [3]]}'),
        ("fcfs", '{"bids": [[1, "x"]]}'),
        ("fcfs", '{"bid": [[1]]}'),
        ("sickest-first", '{"bids": [[1, 2]]}'),
        ("uct", '{"bids": [[1, 2]]}'),
        ("nope", '{"bids": [[1, 2]]}'),
        ("regret-iterative", "not json"),
    ],
)
def test_allocate_refuses_what_the_command_line_refuses(cli, tmp_path, mechanism, text):
    path = tmp_path / "bids.json"
    path.write_text(text)
    want = cli.error("allocate", "--mechanism", mechanism, path, "--json")
    with pytest.raises(aucmdp.Error) as e:
        aucmdp.allocate(mechanism, str(path))
    assert str(e.value) == want


def test_optimum_is_the_command_lines(cli):
    want = cli.json("optimum", TINY)
    assert bits(aucmdp.optimum(TINY)) == bits(want)


def test_optimum_refuses_a_size_too_large(cli):
    want = cli.error("optimum", DEMO)
    with pytest.raises(aucmdp.Error) as e:
        aucmdp.optimum(DEMO)
    assert str(e.value) == want


def test_bound_is_the_command_lines(cli):
    want = cli.json("bound", TINY)
    assert bits(aucmdp.bound(TINY)) == bits(want)


def test_points_and_draws_by_point_or_size():
    sc = aucmdp.Scenario.load(TINY)
    points = sc.points()
    assert [p["patients"] for p in points] == [2, 3]
    by_point = sc.draw(1, point=1)
    by_size = sc.draw(1, patients=3)
    assert by_point.n_patients == by_size.n_patients == 3
    assert by_point.inspect(2) == by_size.inspect(2)
    with pytest.raises(aucmdp.Error, match="point: 2 is out of range"):
        sc.draw(0, point=2)
    with pytest.raises(aucmdp.Error, match="--patients is needed"):
        sc.draw(0)


def test_the_bids_of_a_solution_are_the_simulators():
    pop = aucmdp.Scenario.load(DEMO).draw(0, patients=10)
    sol = pop.solve(0)
    _, regret, q = sol.arrays()
    # Sick, nothing had, at step 0: the first resource's regret, if positive.
    r0 = regret[0, 1, 0]
    got = sol.bids("regret", 0, 1, 0)
    if r0 > 0:
        assert got == [(sol.pathway[0], r0)]
        assert sol.bids("value", 0, 1, 0) == [(sol.pathway[0], q[0, 1, 0])]
    else:
        assert got == []
    with pytest.raises(aucmdp.Error, match="unknown bid kind"):
        sol.bids("both", 0, 1, 0)
