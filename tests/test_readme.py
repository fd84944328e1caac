"""The README's Python snippets run as written (a newcomer pastes exactly those).

Every ```python block of the README is executed in order in one namespace, in a temporary
folder, with three stand-ins for what the snippets leave to the reader (``model``,
``env_or_task``, ``policy``), the saved reward block 4 loads put where it looks, and every
``.learn(frames)`` call cut to one rollout. The values the snippets show (bare expressions)
are kept and checked against what their comments promise.
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import gymnasium as gym
import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _fenced(lang: str) -> list[str]:
    """The README's ```lang code blocks, in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(), flags=re.S | re.M)


class _Shown(ast.NodeTransformer):
    """``expr`` statements become ``_shown.append(expr)``; ``x.learn(n)`` becomes ``x.learn(1)``."""

    def visit_Expr(self, node: ast.Expr) -> ast.stmt:
        self.generic_visit(node)
        call = ast.Call(ast.Attribute(ast.Name("_shown", ast.Load()), "append", ast.Load()), [node.value], [])
        return ast.copy_location(ast.Expr(call), node)

    def visit_Call(self, node: ast.Call) -> ast.Call:
        self.generic_visit(node)
        if isinstance(node.func, ast.Attribute) and node.func.attr == "learn":
            node.args, node.keywords = [ast.Constant(1)], []
        return node


def test_readme_python_blocks_run_as_written(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    from pagar_bench.algorithms.gail import GAIL
    from pagar_bench.demos import Demonstrations
    from pagar_bench.reward import LearnedReward
    from pagar_bench.wrappers import LearnedRewardWrapper

    blocks = _fenced("python")
    assert len(blocks) == 5, "a Python block was added to or taken from the README: give it its checks here"
    monkeypatch.chdir(tmp_path)
    # the reward the wrapper block loads (any saved reward of a MiniGrid task: same spaces)
    GAIL("PAGAR/DoorKey-6x6-v0", demos=1, seed=0).reward.save("runs/pagar/reward")
    ns: dict = {
        "model": "expert",
        "env_or_task": None,  # the user's own env: the CartPole task block 1 makes
        "policy": lambda obs: int(obs[2] > 0),  # a callable obs -> action (push the way the pole leans)
    }
    shown_by_block = []
    for i, code in enumerate(blocks, 1):
        if i == 3:
            ns["env_or_task"] = ns["task"]
        ns["_shown"] = []
        tree = ast.fix_missing_locations(_Shown().visit(ast.parse(code)))
        exec(compile(tree, f"README.md python block {i}", "exec"), ns)
        shown_by_block.append(ns["_shown"])

    # block 1: tasks, the env, the spec, a task of the user's own env
    summary = next(v for v in shown_by_block[0] if isinstance(v, dict))
    assert summary["id"] == "PAGAR/DoorKey-6x6-v0" and 0 < summary["acceptance"] <= 1
    assert ns["obs"].shape == (7, 7, 3) and ns["obs"].dtype == np.uint8
    assert ns["task"].id == "CartPole-v1" and ns["task"].acceptance == 0.9

    # block 2: the expert is acceptable on held-out episodes, with its Wilson interval
    (result,) = shown_by_block[1]
    assert result.episodes == 100 and result.success_rate == 1.0 and result.acceptable
    assert result.ci_low < 1.0 == result.ci_high

    # block 3: cached optimal demonstrations, their transitions, a recording on the user's env
    assert isinstance(ns["d"], Demonstrations) and len(ns["d"]) == 10
    transitions, recorded = shown_by_block[2]
    steps = ns["d"].num_steps
    assert transitions.observations.shape == transitions.next_observations.shape == (steps, 7, 7, 3)
    assert transitions.actions.shape == transitions.terminated.shape == (steps,)
    assert int(transitions.episode_end.sum()) == 10 == int(transitions.terminated.sum())  # optimal: all reach the goal
    assert isinstance(recorded, Demonstrations) and len(recorded) == 5 and recorded.task_id == "CartPole-v1"

    # block 4: the reward loads against the env's spaces; the wrapper keeps the env's own reward
    assert isinstance(ns["reward"], LearnedReward)
    env = ns["env"]
    assert isinstance(env, LearnedRewardWrapper)
    env.reset(seed=0)
    _, r, _, _, info = env.step(0)
    assert np.isfinite(r) and info["original_reward"] == 0.0
    PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0).learn(32)  # trains on it unchanged

    # block 5: a PAGAR learner (one rollout here), its protagonist and reward, saved and loaded
    learner = ns["learner"]  # the one Learner.load rebuilt
    policy, reward, saved = shown_by_block[4]
    assert isinstance(policy, PPO) and isinstance(reward, LearnedReward)
    assert Path(saved).resolve() == tmp_path / "runs/pg"
    assert (tmp_path / "runs/pg/learner.json").is_file() and (tmp_path / "runs/pg/reward").is_dir()
    assert type(learner).__name__ == "PAGARGAIL" and learner.frames > 0
    obs, _ = gym.make("PAGAR/DoorKey-5x5-v0").reset(seed=0)
    assert learner.policy.predict(obs, deterministic=True)[0] in range(7)


def _command_lines() -> list[str]:
    """The README's shell commands: comments dropped, continuation lines joined, optional
    ``[--flag value]`` parts kept as flags (they are options a reader may add)."""
    lines = []
    for block in _fenced("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s#.*$", "", line).replace("[", "").replace("]", "").strip()
            lines += [part.strip() for part in line.split("&&") if part.strip()]
    return lines


def test_readme_commands_name_what_exists():
    """Every ``pagar-bench`` command of the README parses with the CLI's own parser, and every
    script it runs exists and knows the flags it is given."""
    from pagar_bench.cli import build_parser

    root = README.parent
    lines = _command_lines()
    cli = [line.split()[1:] for line in lines if line.startswith("pagar-bench ")]
    scripts = [line.split() for line in lines if line.startswith(("python ", "bash "))]
    assert len(cli) >= 8 and len(scripts) >= 10 and len(cli) + len(scripts) == len(lines), lines
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    for argv in cli:
        args = parser.parse_args(argv)  # argparse exits (SystemExit) on an unknown command or flag
        assert args.command == argv[0]
        for flag in (a for a in argv if a.startswith("--")):  # spelled out, not an abbreviation argparse accepts
            assert flag in commands[argv[0]]._option_string_actions, f"pagar-bench {argv[0]} has no {flag}"
    for _, path, *argv in scripts:
        source = (root / path).read_text()
        for flag in (a for a in argv if a.startswith("--")):
            assert f'"{flag}"' in source, f"{path} has no {flag} option (README: {path} {' '.join(argv)})"
