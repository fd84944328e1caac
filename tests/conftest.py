import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_configure(config):
    import torch

    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """Each test generates demonstrations into its own cache folder."""
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def tiny_config():
    """``tiny_config(algo, **more)``: the algorithm's tiny settings (``tests/tiny.py``)."""
    from tiny import tiny

    return tiny
