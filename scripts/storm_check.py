#!/usr/bin/env python3
"""Checks Pmax=? [ !"collision" U "goal" ] with Storm on a model exported by
`safeturn check --export DIR` (Storm's explicit format), and writes the value of every state.

Usage: .venv/bin/python scripts/storm_check.py DIR   ->  DIR/storm_values.txt, timings on stdout
"""
import sys
import time

import stormpy


def main(d: str) -> None:
    t0 = time.perf_counter()
    model = stormpy.build_model_from_explicit(f"{d}/model.tra", f"{d}/model.lab")
    t1 = time.perf_counter()
    prop = stormpy.parse_properties('Pmax=? [ !"collision" U "goal" ]')[0]
    env = stormpy.Environment()
    mm = env.solver().min_max()
    # Topological value iteration to an absolute precision of 1e-12. (Storm's sound and
    # interval iteration did not terminate on these models: waiting loops form end components;
    # policy iteration did not either on one of them.)
    mm.method = stormpy.environments.MinMaxMethod.TOPOLOGICAL
    mm.precision = stormpy.Rational("1/1000000000000")
    mm.relative_termination_criterion = False
    result = stormpy.model_checking(model, prop, environment=env)
    t2 = time.perf_counter()
    values = result.get_value_vector()
    with open(f"{d}/storm_values.txt", "w") as f:
        for v in values:
            f.write(f"{v:.17g}\n")
    print(f"storm: {model.nr_states} states, {model.nr_choices} choices, "
          f"{model.nr_transitions} transitions; build {t1 - t0:.3f} s, check {t2 - t1:.3f} s")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
