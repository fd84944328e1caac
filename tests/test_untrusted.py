"""Untrusted files: nothing a user receives is unpickled; bad input is one PagarBenchError.

Three kinds of test, each over every loader a stranger's file
can reach: demonstrations (``Demonstrations.load``), learned rewards (``LearnedReward.load``),
learners (``Learner.load``: ``learner.json``, weights, optimiser and RNG state), run records
(``records.load_run``, ``store.submit``, with a reward beside a submission) and checkpoints (``training.read_checkpoint``,
``training.resume``).

1. Hostile files whose unpickling would create a marker file - a pickle, ``torch.save``
   output, an SB3-style ``.zip`` (``torch.save`` members) and an npz holding an object
   array - planted where one of our files is expected: refused, the marker never appears.
   Each payload is then loaded the unsafe way to show it really is live, so the tests
   cannot pass by accident.
2. Size and nesting limits: an oversized or deeply nested JSON file is refused before
   ``json.loads`` is ever called; sizes a file asks for (a billion envs, a layer of a
   billion units, an array header claiming terabytes) are refused before anything is
   allocated.
3. Property-based fuzzing (hypothesis): valid files mutated by byte flips, truncation,
   insertion, or (JSON) deletion of a field or replacement of a value by another JSON value
   of any type. Each load either succeeds or raises :class:`PagarBenchError`, never
   anything else. ``max_examples`` is kept at 40-60 per loader (``PAGAR_BENCH_FUZZ_EXAMPLES``
   raises it for a deeper hunt) and ``deadline=None`` (a
   learner load builds envs and networks, ~50 ms) so the module stays within ~30 s on
   one core; the valid files are built once per module.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pagar_bench import demos as demos_module
from pagar_bench import files, records, store, training
from pagar_bench.algorithms import learner_class
from pagar_bench.algorithms.learner import Learner
from pagar_bench.demos import Demonstrations
from pagar_bench.errors import CorruptFileError, PagarBenchError, UntrustedFileError
from pagar_bench.reward import LearnedReward
from tiny import PPO_TINY

TASK = "PAGAR/DoorKey-5x5-v0"
TINY = PPO_TINY
# PAGAR_BENCH_FUZZ_EXAMPLES=2000 for a deeper hunt than the suite's default
_EXAMPLES = int(os.environ.get("PAGAR_BENCH_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
FUZZ_SLOW = settings(max_examples=max(_EXAMPLES * 2 // 3, 1), deadline=None,
                     suppress_health_check=[HealthCheck.too_slow], database=None)


class _Marker:
    """Unpickling this creates the file ``path`` (pickle calls ``open(path, "w")``)."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


# ------------------------------------------------------------------------------ valid files


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """One valid file of every kind: demos, a learner (with its reward), a finished run, a checkpoint."""
    root = tmp_path_factory.mktemp("valid")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PAGAR_BENCH_CACHE", str(root / "cache"))
        d = demos_module.load(TASK, episodes=2)
        d.save(root / "demos.npz")
        learner = learner_class("gail")(TASK, demos=d, seed=0, **TINY).learn(64)
        learner.save(root / "learner", training_state=True)
        run = training.RunConfig(algo="gail", task=TASK, demos=2, frames=128, eval_every=64, eval_episodes=2,
                                 final_eval_episodes=2, overrides=dict(TINY))
        training.train(run, root / "run", tensorboard=False)
        # a checkpoint as a killed run leaves it: stop the second run after its first checkpoint
        klass = learner_class("gail")
        original = klass._iteration
        calls = [0]

        def killed(self):
            calls[0] += 1
            if calls[0] == 3:
                raise KeyboardInterrupt
            return original(self)

        mp.setattr(klass, "_iteration", killed)
        with pytest.raises(KeyboardInterrupt):
            training.train(training.RunConfig(**{**run.__dict__, "frames": 256}), root / "killed", tensorboard=False)
    assert (root / "killed" / "checkpoint" / "state.json").is_file()
    return root


def _copy(valid: Path, name: str, tmp: Path) -> Path:
    src = valid / name
    dst = tmp / name
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy(src, dst)
    return dst


# -------------------------------------------------------------------------- hostile files


def _plant(kind: str, path: Path, marker: Path) -> None:
    """Write a file at ``path`` whose unpickling (the unsafe way) creates ``marker``."""
    if kind == "pickle":
        path.write_bytes(pickle.dumps({"weights": _Marker(marker)}))
    elif kind == "torch.save":
        torch.save({"weights": _Marker(marker)}, path)
    elif kind == "sb3-zip":
        inner = path.parent / ".policy.pth"
        torch.save({"policy": _Marker(marker)}, inner)
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("data", json.dumps({"policy_class": "ActorCriticPolicy"}))
            zf.write(inner, "policy.pth")
            zf.writestr("_stable_baselines3_version", "2.4.0")
        inner.unlink()
    else:
        raise ValueError(kind)


def _is_live(kind: str, path: Path, marker: Path) -> bool:
    """Load the planted file the unsafe way; True if that created the marker."""
    if kind == "pickle":
        pickle.loads(path.read_bytes())
    elif kind == "torch.save":
        with tempfile.TemporaryDirectory() as tmp:  # torch.load reads a *.safetensors name as safetensors
            torch.load(shutil.copy(path, Path(tmp) / "payload.pt"), weights_only=False)
    else:
        with zipfile.ZipFile(path) as zf:
            with tempfile.TemporaryDirectory() as tmp:
                torch.load(zf.extract("policy.pth", tmp), weights_only=False)
    return marker.exists()


KINDS = ["pickle", "torch.save", "sb3-zip"]


# (case, what is copied from `valid`, file replaced by the payload, how it is loaded, expected error);
# a payload under a .safetensors name is seen for what it is (pickle or zip magic): untrusted
CASES = [
    ("demos file", None, "demos.npz", lambda p: Demonstrations.load(p / "demos.npz"), UntrustedFileError),
    ("reward file offered as a reward", None, "reward.pt", lambda p: LearnedReward.load(p / "reward.pt"),
     UntrustedFileError),
    ("SB3 zip offered as a reward", None, "model.zip", lambda p: LearnedReward.load(p / "model.zip"),
     UntrustedFileError),
    ("pickle beside no safetensors", "learner", "learner/reward/reward.pkl",
     lambda p: _strip_and_load_reward(p), UntrustedFileError),
    ("reward model.safetensors", "learner", "learner/reward/model.safetensors",
     lambda p: LearnedReward.load(p / "learner" / "reward"), UntrustedFileError),
    ("reward config.json", "learner", "learner/reward/config.json",
     lambda p: LearnedReward.load(p / "learner" / "reward"), CorruptFileError),
    ("SB3 zip offered as a learner", None, "policy.zip", lambda p: Learner.load(p / "policy.zip"), UntrustedFileError),
    ("learner dir of an SB3 model", None, "sb3/model.zip", lambda p: Learner.load(p / "sb3"), UntrustedFileError),
    ("learner weights.safetensors", "learner", "learner/weights.safetensors",
     lambda p: Learner.load(p / "learner"), UntrustedFileError),
    ("learner training_state.safetensors", "learner", "learner/training_state.safetensors",
     lambda p: Learner.load(p / "learner"), UntrustedFileError),
    ("learner.json", "learner", "learner/learner.json", lambda p: Learner.load(p / "learner"), CorruptFileError),
    ("run record", "run", "run/run.json", lambda p: records.load_run(p / "run" / "run.json"), CorruptFileError),
    ("submission", None, "submission.json", lambda p: store.submit(p / "submission.json", into=p / "board"),
     CorruptFileError),
    ("reward beside a submission", "run", "run/run.reward/model.safetensors", lambda p: _submit_with_reward(p),
     UntrustedFileError),
    ("checkpoint state.json", "killed", "killed/checkpoint/state.json",
     lambda p: training.resume(p / "killed", tensorboard=False), CorruptFileError),
    ("checkpoint weights", "killed", "killed/checkpoint/learner/weights.safetensors",
     lambda p: training.resume(p / "killed", tensorboard=False), UntrustedFileError),
]


def _submit_with_reward(p: Path):
    """A run submitted with a reward beside it whose weights are the payload (its card is the run's)."""
    shutil.copy(p / "run" / "reward" / "config.json", p / "run" / "run.reward" / "config.json")
    return store.submit(p / "run" / "run.json", into=p / "board")


def _strip_and_load_reward(p: Path):
    (p / "learner" / "reward" / "model.safetensors").unlink()
    return LearnedReward.load(p / "learner" / "reward")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_file_is_refused_and_never_unpickled(valid, tmp_path, monkeypatch, case, kind):
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(valid / "cache"))
    _, source, target, load, expected = case
    if source:
        _copy(valid, source, tmp_path)
    path = tmp_path / target
    path.parent.mkdir(parents=True, exist_ok=True)
    marker = tmp_path / "pwned"
    _plant(kind, path, marker)
    with pytest.raises(PagarBenchError) as info:
        load(tmp_path)
    assert not marker.exists(), "the payload ran"
    message = str(info.value)
    assert "\n" not in message and str(tmp_path) in message  # one line, naming the file
    assert isinstance(info.value, expected), f"{type(info.value).__name__}: {message}"
    assert _is_live(kind, path, marker)  # the file really was dangerous


def test_npz_with_an_object_array_is_refused_and_never_unpickled(valid, tmp_path):
    marker = tmp_path / "pwned"
    with np.load(valid / "demos.npz") as f:
        arrays = {k: f[k] for k in f.files}
    arrays["observations"] = np.array([_Marker(marker)], dtype=object)
    np.savez(tmp_path / "demos.npz", **arrays)
    with pytest.raises(UntrustedFileError, match="object arrays"):
        Demonstrations.load(tmp_path / "demos.npz")
    assert not marker.exists()
    np.load(tmp_path / "demos.npz", allow_pickle=True)["observations"]
    assert marker.exists()


def test_a_real_sb3_model_zip_is_refused_as_demos_reward_and_learner(tmp_path):
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "CartPole-v1", n_steps=64, device="cpu").save(tmp_path / "model.zip")
    with pytest.raises(UntrustedFileError, match="never unpickled"):
        Demonstrations.load(tmp_path / "model.zip")
    with pytest.raises(UntrustedFileError, match="never loaded"):
        LearnedReward.load(tmp_path / "model.zip")
    with pytest.raises(UntrustedFileError, match="never loaded"):
        Learner.load(tmp_path / "model.zip")


# ----------------------------------------------------------------------- limits and sizes


def _nothing_built(monkeypatch):
    """Fail the test if any torch module is constructed from here on: a refusal must come first."""
    def refuse(*args, **kwargs):
        raise AssertionError("a torch module was built from input that should have been refused first")

    monkeypatch.setattr(torch.nn.Module, "__init__", refuse)


def _no_json_parse(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("json.loads was called on input that should have been refused unparsed")

    monkeypatch.setattr(files.json, "loads", refuse)


@pytest.mark.parametrize("name,load", [
    ("learner/learner.json", lambda p: Learner.load(p / "learner")),
    ("learner/reward/config.json", lambda p: LearnedReward.load(p / "learner" / "reward")),
    ("run/run.json", lambda p: records.load_run(p / "run" / "run.json")),
    ("killed/checkpoint/state.json", lambda p: training.read_checkpoint(p / "killed" / "checkpoint")),
])
def test_deeply_nested_and_oversized_json_are_refused_before_parsing(valid, tmp_path, monkeypatch, name, load):
    for d in ("learner", "run", "killed"):
        _copy(valid, d, tmp_path)
    path = tmp_path / name
    _no_json_parse(monkeypatch)
    path.write_text("[" * 200_000 + "]" * 200_000)  # json.loads would raise RecursionError
    with pytest.raises(CorruptFileError, match="nested 200,000 deep|nested 200000 deep"):
        load(tmp_path)
    path.write_text('{"pad": "' + "x" * (17 << 20) + '"}')  # refused by its size, unparsed (json.loads refuses)
    with pytest.raises(CorruptFileError, match="more than the"):
        load(tmp_path)


def test_json_limits_refuse_nan_infinity_and_overflowing_numbers(tmp_path):
    for text in ('{"x": NaN}', '{"x": -Infinity}', '{"x": 1e999}', "[" * 40 + "]" * 40, '{"x": "\\ud800"'):
        (tmp_path / "f.json").write_text(text)
        with pytest.raises(CorruptFileError):
            files.load_json_limited(tmp_path / "f.json")
    # brackets inside strings do not count toward the depth
    (tmp_path / "f.json").write_text(json.dumps({"s": "[" * 1000, "t": ["\\\"[["]}))
    assert files.load_json_limited(tmp_path / "f.json", max_depth=2)["s"] == "[" * 1000


@pytest.mark.parametrize("field,value", [("n_envs", 10**9), ("n_steps", 10**9), ("bottleneck", 10**8),
                                         ("lr", -1.0), ("gamma", 2.0), ("n_envs", "16"), ("normalize_reward", 1),
                                         ("transform", "rm -rf /")])
def test_learner_json_config_values_are_checked_before_anything_is_built(valid, tmp_path, monkeypatch, field, value):
    _copy(valid, "learner", tmp_path)
    meta_path = tmp_path / "learner" / "learner.json"
    meta = json.loads(meta_path.read_text())
    meta["config"][field] = value
    meta_path.write_text(json.dumps(meta))
    _nothing_built(monkeypatch)
    with pytest.raises(CorruptFileError, match=field):
        Learner.load(tmp_path / "learner")


@pytest.mark.parametrize("edit", [
    lambda c: c["architecture"].update(hidden=[10**9]),
    lambda c: c["architecture"].update(hidden=[64] * 100),
    lambda c: c["observation_space"].update(shape=[100000, 100000]),
    lambda c: c["action_space"].update(n=10**12),
])
def test_reward_config_sizes_are_refused_before_allocating(valid, tmp_path, monkeypatch, edit):
    _copy(valid, "learner", tmp_path)
    config_path = tmp_path / "learner" / "reward" / "config.json"
    config = json.loads(config_path.read_text())
    edit(config)
    config_path.write_text(json.dumps(config))
    _nothing_built(monkeypatch)
    with pytest.raises(CorruptFileError):
        LearnedReward.load(tmp_path / "learner" / "reward")


def test_demos_array_header_claiming_terabytes_is_refused_before_allocating(valid, tmp_path, monkeypatch):
    with np.load(valid / "demos.npz") as f:
        arrays = {k: f[k] for k in f.files}
    np.savez(tmp_path / "demos.npz", **arrays)
    # rewrite the 'rewards' header in place to claim 2**40 float32s
    with zipfile.ZipFile(tmp_path / "demos.npz") as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    raw = members["rewards.npy"]
    header_len = int.from_bytes(raw[8:10], "little")
    header = raw[10:10 + header_len].decode("latin1")
    shape = header.split("'shape': ")[1].split(")")[0] + ")"
    huge = header.replace(shape, "(1099511627776,)").ljust(header_len)[:header_len - 1] + "\n"
    members["rewards.npy"] = raw[:10] + huge.encode("latin1") + raw[10 + header_len:]
    with zipfile.ZipFile(tmp_path / "demos.npz", "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    def no_read(*args, **kwargs):
        raise AssertionError("an array was read from a file whose header should have been refused")

    monkeypatch.setattr(np.lib.format, "read_array", no_read)  # what np.load's npz reads arrays with
    with pytest.raises(CorruptFileError, match="claims shape"):
        Demonstrations.load(tmp_path / "demos.npz")


def test_run_config_from_a_file_is_checked_field_by_field(valid, tmp_path, monkeypatch):
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(valid / "cache"))
    _copy(valid, "killed", tmp_path)
    state_path = tmp_path / "killed" / "checkpoint" / "state.json"
    for field, value in [("seed", 10**6), ("frames", -5), ("algo", "dagger"), ("overrides", {"n_envs": 10**9}),
                         ("task", "PAGAR/Nope-v0"), ("demos", True)]:
        state = json.loads(state_path.read_text())
        state["run"][field] = value
        state_path.write_text(json.dumps(state))
        with pytest.raises(PagarBenchError):
            training.resume(tmp_path / "killed", tensorboard=False)
    assert not (tmp_path / "killed" / "run.json").exists()


# ------------------------------------------------------------------------------- fuzzing


def _json_value():
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=False,
                        allow_infinity=False), st.text(max_size=12))
    return st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                          st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                        max_leaves=6)


@st.composite
def mutated_json(draw, document):
    """``document`` (parsed JSON) with one field deleted, replaced, or added somewhere inside."""
    doc = json.loads(json.dumps(document))
    node = doc
    while True:  # walk down a random path; stop at some container
        children = list(node.items()) if isinstance(node, dict) else list(enumerate(node)) if isinstance(node, list) else []
        containers = [(k, v) for k, v in children if isinstance(v, (dict, list)) and v]
        if not containers or draw(st.booleans()):
            break
        _, node = draw(st.sampled_from(containers))
    keys = list(node) if isinstance(node, dict) else list(range(len(node)))
    action = draw(st.sampled_from(["delete", "replace", "add"])) if keys else "add"
    if action == "delete":
        del node[draw(st.sampled_from(keys))]
    elif action == "replace":
        node[draw(st.sampled_from(keys))] = draw(_json_value())
    elif isinstance(node, dict):
        node[draw(st.text(max_size=8))] = draw(_json_value())
    else:
        node.append(draw(_json_value()))
    return doc


@st.composite
def mutated_bytes(draw, data: bytes):
    """``data`` with bytes flipped, or truncated, or with bytes inserted."""
    action = draw(st.sampled_from(["flip", "truncate", "insert"]))
    buf = bytearray(data)
    if action == "truncate":
        return bytes(buf[:draw(st.integers(0, len(buf) - 1))])
    if action == "insert":
        at = draw(st.integers(0, len(buf)))
        return bytes(buf[:at] + draw(st.binary(min_size=1, max_size=16)) + buf[at:])
    for _ in range(draw(st.integers(1, 8))):
        at = draw(st.integers(0, len(buf) - 1))
        buf[at] ^= draw(st.integers(1, 255))
    return bytes(buf)


def _loads_or_refuses(load, *args) -> None:
    """The property: ``load`` succeeds or raises PagarBenchError; anything else fails the test."""
    try:
        load(*args)
    except PagarBenchError as e:
        assert str(e).strip(), "an error must say what is wrong"


@pytest.fixture(scope="module")
def originals(valid):
    from synthetic_runs import with_transfer

    return {
        "demos": (valid / "demos.npz").read_bytes(),
        # the optional fields too: a recommended reading, a transfer measurement
        "reward_config": {**json.loads((valid / "learner" / "reward" / "config.json").read_text()),
                          "serve_as": "log(1-D)"},
        "reward_weights": (valid / "learner" / "reward" / "model.safetensors").read_bytes(),
        "learner_json": json.loads((valid / "learner" / "learner.json").read_text()),
        "learner_weights": (valid / "learner" / "weights.safetensors").read_bytes(),
        "run": with_transfer(json.loads((valid / "run" / "run.json").read_text()), 0.5),
        "state": json.loads((valid / "killed" / "checkpoint" / "state.json").read_text()),
    }


@FUZZ
@given(data=st.data())
def test_fuzzed_demonstration_files_load_or_raise_our_error(valid, originals, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demos.npz"
        if data.draw(st.booleans()):
            path.write_bytes(data.draw(mutated_bytes(originals["demos"])))
        else:  # a well-formed npz whose JSON header is mutated
            with np.load(valid / "demos.npz") as f:
                arrays = {k: f[k] for k in f.files}
            header = json.loads(arrays["header"].tobytes())
            arrays["header"] = np.frombuffer(json.dumps(data.draw(mutated_json(header))).encode(), dtype=np.uint8)
            np.savez(path, **arrays)
        _loads_or_refuses(Demonstrations.load, path, TASK)


@FUZZ
@given(data=st.data())
def test_fuzzed_reward_configs_and_weights_load_or_raise_our_error(valid, originals, data):
    with tempfile.TemporaryDirectory() as tmp:
        reward = Path(tmp) / "reward"
        shutil.copytree(valid / "learner" / "reward", reward)
        choice = data.draw(st.sampled_from(["config-json", "config-bytes", "weights"]))
        if choice == "config-json":
            (reward / "config.json").write_text(json.dumps(data.draw(mutated_json(originals["reward_config"]))))
        elif choice == "config-bytes":
            raw = json.dumps(originals["reward_config"]).encode()
            (reward / "config.json").write_bytes(data.draw(mutated_bytes(raw)))
        else:
            (reward / "model.safetensors").write_bytes(data.draw(mutated_bytes(originals["reward_weights"])))
        _loads_or_refuses(LearnedReward.load, reward)


@FUZZ_SLOW
@given(data=st.data())
def test_fuzzed_learners_load_or_raise_our_error(valid, originals, data):
    with tempfile.TemporaryDirectory() as tmp:
        learner = Path(tmp) / "learner"
        shutil.copytree(valid / "learner", learner)
        choice = data.draw(st.sampled_from(["json", "json-bytes", "weights"]))
        if choice == "json":
            (learner / "learner.json").write_text(json.dumps(data.draw(mutated_json(originals["learner_json"]))))
        elif choice == "json-bytes":
            raw = json.dumps(originals["learner_json"]).encode()
            (learner / "learner.json").write_bytes(data.draw(mutated_bytes(raw)))
        else:
            (learner / "weights.safetensors").write_bytes(data.draw(mutated_bytes(originals["learner_weights"])))
        _loads_or_refuses(Learner.load, learner)


@FUZZ
@given(data=st.data())
def test_fuzzed_run_records_and_submissions_load_or_raise_our_error(originals, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.json"
        if data.draw(st.booleans()):
            path.write_text(json.dumps(data.draw(mutated_json(originals["run"]))))
        else:
            path.write_bytes(data.draw(mutated_bytes(json.dumps(originals["run"]).encode())))
        _loads_or_refuses(records.load_run, path)
        _loads_or_refuses(store.submit, path, Path(tmp) / "board")


@FUZZ
@given(data=st.data())
def test_fuzzed_checkpoint_states_load_or_raise_our_error(valid, originals, data):
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = Path(tmp) / "checkpoint"
        checkpoint.mkdir()
        if data.draw(st.booleans()):
            (checkpoint / "state.json").write_text(json.dumps(data.draw(mutated_json(originals["state"]))))
        else:
            raw = json.dumps(originals["state"]).encode()
            (checkpoint / "state.json").write_bytes(data.draw(mutated_bytes(raw)))
        _loads_or_refuses(training.read_checkpoint, checkpoint)


def test_the_valid_files_themselves_load(valid, originals, monkeypatch, tmp_path):
    """The fuzz tests start from files that load: a mutation is what makes them fail."""
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(valid / "cache"))
    shutil.copytree(valid / "learner" / "reward", tmp_path / "reward")
    (tmp_path / "reward" / "config.json").write_text(json.dumps(originals["reward_config"]))
    assert LearnedReward.load(tmp_path / "reward").reading == "log(1-D)"
    files.write_json_atomic(tmp_path / "run.json", originals["run"])
    assert records.load_run(tmp_path / "run.json")["transfer"][0]["success_rate"] == 0.5
    assert len(Demonstrations.load(valid / "demos.npz", TASK)) == 2
    assert LearnedReward.load(valid / "learner" / "reward").kind == "state-action"
    assert Learner.load(valid / "learner").frames == 64
    assert records.load_run(valid / "run" / "run.json")["frames"] == 128
    assert training.read_checkpoint(valid / "killed" / "checkpoint")["frames"] == 128


def test_a_safetensors_file_whose_header_length_begins_with_a_pickle_or_zip_byte_is_read(tmp_path):
    """The 8-byte header length of a safetensors file is little-endian: one of every 256 files
    begins with 0x80, the pickle magic (a learner's weights did). Its framing is checked first."""
    from safetensors.torch import save_file

    from pagar_bench.files import read_safetensors

    tensors = {"w": torch.arange(4, dtype=torch.float32)}
    # the header's length: 0x..80 within a few hundred bytes of padding; "PK" is 0x4B50 = 19280 bytes
    for target, pads in ((b"\x80", range(400)), (b"PK", range(19000, 19400))):
        for pad in pads:
            path = tmp_path / "w.safetensors"
            save_file(tensors, str(path), metadata={"pad": "x" * pad})
            head = path.read_bytes()[:len(target)]
            if head == target:
                break
        else:
            pytest.skip(f"no padding gave a header length beginning with {target!r}")
        back = read_safetensors(path, fix="save it again")
        assert torch.equal(back["w"], tensors["w"])
