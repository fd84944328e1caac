"""What tells two trained learners apart when their tiny runs' curves cannot (imported by the
reproducibility, fault and sweep tests): a digest of the weights a learner ends with."""

from __future__ import annotations

import hashlib
from typing import Any


def learner_digest(learner: Any) -> str:
    """sha256 over every network the learner saves (its ``_modules()``: policies, antagonist,
    classifier, Q and target Q) and its reward, each tensor named, with shape and dtype. Two
    runs that trained the same weights have the same digest; one step apart and they differ."""
    digest = hashlib.sha256()
    for prefix, module in sorted({**learner._modules(), "reward": learner.reward}.items()):
        for name, tensor in sorted(module.state_dict().items()):
            array = tensor.detach().cpu().numpy()
            digest.update(f"{prefix}.{name}:{array.dtype}:{array.shape}".encode() + array.tobytes())
    return digest.hexdigest()
