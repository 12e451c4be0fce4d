#!/usr/bin/env python3
"""Checks Pmax=? [ !"collision" U "goal" ] with Storm on a model exported by
`safeturn check --export DIR` (Storm's explicit format), and writes the value of every state.

Usage: .venv/bin/python scripts/storm_check.py DIR [PRECISION]
  ->  DIR/storm_values.txt (one value per state), one summary line on stdout

Storm runs in sound mode (`--sound`) with interval iteration (`--minmax:method ii`) to an
absolute precision (default 1e-6), so every value is within PRECISION of the model's true value.
For maximal until probabilities Storm eliminates the end components first (sound methods require
a unique fixed point). The topological solver in sound mode (optimistic value iteration inside
each component) did not terminate on the tiny export with pedestrians appearing ("did not
terminate after 20 refinements", killed after 13 min); interval and sound value iteration take
about 2 s there.
"""
import sys
import time
from fractions import Fraction

import stormpy


def main(d: str, precision: str) -> None:
    t0 = time.perf_counter()
    model = stormpy.build_model_from_explicit(f"{d}/model.tra", f"{d}/model.lab")
    t1 = time.perf_counter()
    prop = stormpy.parse_properties('Pmax=? [ !"collision" U "goal" ]')[0]
    env = stormpy.Environment()
    solver = env.solver()
    solver.force_soundness = True
    mm = solver.min_max()
    mm.method = stormpy.environments.MinMaxMethod.INTERVAL_ITERATION
    frac = Fraction(precision)
    mm.precision = stormpy.Rational(f"{frac.numerator}/{frac.denominator}")
    mm.relative_termination_criterion = False
    result = stormpy.model_checking(model, prop, environment=env)
    t2 = time.perf_counter()
    values = result.get_value_vector()
    with open(f"{d}/storm_values.txt", "w") as f:
        for v in values:
            f.write(f"{v:.17g}\n")
    print(f"storm (sound, interval iteration, absolute precision {float(frac):.0e}): "
          f"{model.nr_states} states, {model.nr_choices} choices, "
          f"{model.nr_transitions} transitions; build {t1 - t0:.3f} s, check {t2 - t1:.3f} s")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2] if len(sys.argv) == 3 else "1e-6")
