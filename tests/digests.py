"""What tells two trained learners apart when their tiny runs' curves cannot (imported by the
reproducibility, fault and sweep tests): a digest of the weights a learner ends with."""

from __future__ import annotations

import hashlib
from typing import Any


def learner_digest(learner: Any) -> str:
    """sha256 over the learner's reward and its policy's weights, each tensor named. Two runs
    that trained the same weights have the same digest; one step apart and they differ."""
    digest = hashlib.sha256()
    modules = {"reward": learner.reward}
    policy = getattr(getattr(learner, "policy", None), "policy", None)  # an SB3 model's torch module
    if policy is not None:
        modules["policy"] = policy
    for prefix, module in modules.items():
        for name, tensor in sorted(module.state_dict().items()):
            digest.update(f"{prefix}.{name}".encode() + tensor.detach().cpu().numpy().tobytes())
    return digest.hexdigest()
