"""What tells two trained learners apart when their tiny runs' curves cannot (imported by the
reproducibility, fault and sweep tests): a digest of the weights a learner ends with."""

from pagar_bench.algorithms.persistence import weights_digest as learner_digest

__all__ = ["learner_digest"]
