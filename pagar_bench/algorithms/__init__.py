"""The learners: PAGAR (on GAIL, VAIL, AIRL or f-IRL), GAIL, VAIL, AIRL, IQ-Learn and f-IRL.

Every learner has SB3's shape: ``Algo(task, demos, seed=0, **config)``, ``.learn(frames)``,
``.reward`` (a :class:`pagar_bench.reward.LearnedReward`), ``.policy`` (an SB3 model),
``.save(dir)`` and ``Algo.load(dir)``. The registry maps CLI names to classes by import path,
so reading it imports no learner (and no torch). The modules: ``docs/algorithms/README.md``.
"""

from __future__ import annotations

import importlib

from pagar_bench.errors import PagarBenchError

# CLI name -> "module:Class"
ALGORITHMS: dict[str, str] = {
    "gail": "pagar_bench.algorithms.gail:GAIL",
    "vail": "pagar_bench.algorithms.gail:VAIL",
    "airl": "pagar_bench.algorithms.gail:AIRL",
    "pagar-gail": "pagar_bench.algorithms.pagar:PAGARGAIL",
    "pagar-vail": "pagar_bench.algorithms.pagar:PAGARVAIL",
    "pagar-airl": "pagar_bench.algorithms.pagar:PAGARAIRL",
    "pagar-firl": "pagar_bench.algorithms.pagar:PAGARFIRL",
    "iq-learn": "pagar_bench.algorithms.iq_learn:IQLearn",
    "f-irl": "pagar_bench.algorithms.f_irl:FIRL",
}


def learner_class(name: str) -> type:
    """The learner class registered under ``name`` (e.g. ``"pagar-gail"``)."""
    if name not in ALGORITHMS:
        raise PagarBenchError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
    module, cls = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module), cls)
