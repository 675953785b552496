"""Paired scripted trials of benchmark two, the paper's fixtures rendered and not, the same seed: how much of the path
deviation the full fixture removes (the fading policy's `reliance`, docs/calibration.md#adaptation).

    python examples/04_assisted_pairs.py novice,intermediate 0 3
"""

import json
import sys

from twinscope.app.trials.trial import TrialLoop, TrialSpec

trainees, first, last = sys.argv[1].split(","), int(sys.argv[2]), int(sys.argv[3])
for trainee in trainees:
    for seed in range(first, last):
        deviation = {}
        for assist in (False, True):
            summary = TrialLoop(TrialSpec(benchmark=2, assist=assist, trainee=trainee, seed=seed)).run()
            deviation[assist] = summary["path_deviation_rms_mm"]
        removed = 1.0 - deviation[True] / deviation[False]
        print(
            json.dumps(
                {"trainee": trainee, "seed": seed, "unassisted_mm": deviation[False], "assisted_mm": deviation[True], "removed": removed}
            )
        )
