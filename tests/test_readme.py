"""The README's Python snippets run as written (a newcomer pastes exactly those).

Every ```python block of the README is executed in order in one namespace, in a temporary
folder, with three stand-ins for what the snippets leave to the reader (``model``,
``env_or_task``, ``policy``), the saved reward block 4 loads put where it looks, and every
``.learn(frames)`` call cut to one rollout. The values the snippets show (bare expressions)
are kept and checked against what their comments promise.

The maintainer's guide (docs/maintaining.md) cannot rot silently either: every path, task
id, module, function and test it names in code font exists, and its commands parse.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import inspect
import re
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"
MAINTAINING = README.parent / "docs" / "maintaining.md"


def _fenced(lang: str, path: Path = README) -> list[str]:
    """The ```lang code blocks of ``path`` (the README), in order."""
    return re.findall(rf"^```{lang}\n(.*?)^```", path.read_text(), flags=re.S | re.M)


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


def _command_lines(path: Path = README) -> list[str]:
    """The shell commands of ``path`` (the README): comments dropped, continuation lines
    joined, optional ``[--flag value]`` parts kept as flags (they are options a reader may add)."""
    lines = []
    for block in _fenced("bash", path):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s#.*$", "", line).replace("[", "").replace("]", "").strip()
            lines += [part.strip() for part in line.split("&&") if part.strip()]
    return lines


def test_readme_commands_name_what_exists():
    """Every ``pagar-bench`` command of the README parses with the CLI's own parser, and every
    script it runs exists and knows the flags it is given."""
    lines = _command_lines()
    cli = [line.split()[1:] for line in lines if line.startswith("pagar-bench ")]
    scripts = [line.split() for line in lines if line.startswith(("python ", "bash "))]
    assert len(cli) >= 8 and len(scripts) >= 10 and len(cli) + len(scripts) == len(lines), lines
    _check_commands(cli, scripts, "README")


def _check_commands(cli: list[list[str]], scripts: list[list[str]], where: str) -> None:
    """``cli``: ``pagar-bench`` argument lists, each parsed by the CLI's own parser with its
    flags spelled out; ``scripts``: ``python|bash PATH ARGS`` lines, each PATH a file of the
    repository whose source names every ``--flag`` it is given."""
    from pagar_bench.cli import build_parser

    root = README.parent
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
            assert f'"{flag}"' in source, f"{path} has no {flag} option ({where}: {path} {' '.join(argv)})"


# -- docs/maintaining.md ----------------------------------------------------------------

#: where each package's modules live: folder -> package, from pyproject's package-dir
_PACKAGE_DIRS = {folder: package for package, folder in tomllib.loads(
    (README.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"].items()}
#: first parts of paths that running things makes, not that the repository holds
_RUNTIME = {"runs", ".venv", "..", "~"}
#: what ends a file's name (``run.json``), not a module's attribute
_FILE_SUFFIXES = {"py", "md", "json", "sh", "toml", "safetensors", "npz", "png", "html", "log", "lock", "tmp",
                  "zip", "pt", "pkl"}
_PATH = re.compile(r"[\w.~<>*-]+(?:/[\w.<>*-]*)+")  # tasks/spec.py, leaderboards/runs/<suite>/, PAGAR/...
_DOTTED = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+(?:\(\))?")  # pagar_bench.sweep, sweep.plan, Learner.load
_TEST = re.compile(r"test_\w+")
_IDENTIFIER = re.compile(r"_?[a-z]\w*_\w*|_[a-z]\w*|[A-Z][A-Z0-9_]{2,}")  # _setup, git_dirty, TINY_BY_ALGO
#: dotted names that are not the package's: other libraries, and attributes of a run record or env
_NOT_OURS = {"torch", "np", "gym", "env", "self", "info", "final"}
#: words in code font that are placeholders or git's, not names of this repository
_PLACEHOLDERS = {"HEAD", "NAME"}
_MISSING = object()


def _short_names() -> dict[str, list[tuple[str, str | None]]]:
    """What a dotted name's first part may mean: a module of the package by its file's stem
    (a package by its folder's name), or a top-level class, function or constant by the
    modules defining it: ``name -> [(module, attribute or None)]``, read from the sources."""
    root = README.parent
    names: dict[str, list[tuple[str, str | None]]] = {}
    for folder, package in _PACKAGE_DIRS.items():
        for path in sorted((root / folder).rglob("*.py")):
            if "__pycache__" in path.parts or path.name == "__main__.py":  # importing it runs the CLI
                continue
            parts = path.relative_to(root / folder).with_suffix("").parts
            module = ".".join((package, *(parts[:-1] if parts[-1] == "__init__" else parts)))
            names.setdefault(module.rsplit(".", 1)[-1], []).append((module, None))
            for node in ast.parse(path.read_text()).body:
                if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
                    defined = [node.name]
                elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                    targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                    defined = [t.id for t in targets if isinstance(t, ast.Name)]
                else:
                    continue
                for name in defined:
                    names.setdefault(name, []).append((module, name))
    return names


def _attribute(obj, name: str):
    """``obj.name``: a submodule first (``pagar_bench.tasks.spec`` is the module, not the
    function the package re-exports), then an attribute, then a declared but unset class
    attribute (a dataclass field without default, an annotated ``ClassVar``) as ``None``."""
    if hasattr(obj, "__path__") and importlib.util.find_spec(f"{obj.__name__}.{name}") is not None:
        return importlib.import_module(f"{obj.__name__}.{name}")
    if hasattr(obj, name):
        found = getattr(obj, name)
        if (inspect.ismodule(obj) and (inspect.isclass(found) or inspect.isfunction(found))
                and found.__module__ != obj.__name__ and name not in getattr(obj, "__all__", ())):
            return _MISSING  # imported there, not defined or re-exported there: name the module that defines it
        return found
    if isinstance(obj, type) and any(name in vars(k).get("__annotations__", {}) for k in obj.__mro__):
        return None
    return _MISSING


def _name_problem(token: str, names: dict) -> str | None:
    first, *rest = token.removesuffix("()").split(".")
    for module, attr in names[first]:
        obj = importlib.import_module(module)
        for part in ([attr] if attr else []) + rest:
            obj = _MISSING if obj is None else _attribute(obj, part)
            if obj is _MISSING:
                break
        else:
            return None
    return f"{token}: no such name in {', '.join(sorted({m for m, _ in names[first]}))}"


def _path_problem(token: str) -> str | None:
    from pagar_bench.errors import PagarBenchError
    from pagar_bench.tasks import spec

    first = token.split("/", 1)[0]
    if first == "PAGAR":  # a task id
        if "<" in token or "*" in token:
            return None
        try:
            return None if spec(token).id == token else f"{token}: the task's id is {spec(token).id}"
        except PagarBenchError:
            return f"{token}: no task has this id"
    if first.startswith("<") or first in _RUNTIME:  # relative to a placeholder, or made by running
        return None
    pattern = re.sub(r"<[^>/]*>", "*", token).rstrip("/")  # runs/<suite>/ must match something
    return None if any(README.parent.glob(pattern)) else f"{token}: no such file or folder in the repository"


def test_maintaining_guide_names_what_exists():
    """Every repository path (up to a placeholder: ``leaderboards/runs/<suite>/`` must match
    a folder), task id, module, function (``pagar_bench.sweep.sweep``, ``sweep.plan``,
    ``Learner.load``) and test the maintainer's guide names in code font or in its commands
    exists, and every other identifier it names bare (``_setup``, ``TINY_BY_ALGO``) appears in
    the sources; its links resolve; its shell commands parse as the README's do. Dotted names
    of other libraries and of records (``torch.load``, ``final.threshold``) and paths under
    ``runs/`` are left alone; any other dotted name must start with one of ours."""
    root = README.parent
    text = MAINTAINING.read_text()
    inline = re.findall(r"`([^`\n]+)`", re.sub(r"^```.*?^```", "", text, flags=re.S | re.M))
    lines = _command_lines(MAINTAINING)
    tokens = dict.fromkeys(tok for chunk in inline + lines for tok in chunk.split())
    names = _short_names()
    tests = {node.name for path in sorted((root / "tests").glob("test_*.py"))
             for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.FunctionDef)}
    sources = "\n".join(p.read_text() for folder in ("pagar_bench", "tasks", "wrappers", "tests", "benchmarks", "scripts")
                        for p in sorted((root / folder).rglob("*")) if p.suffix in (".py", ".json", ".sh"))
    problems, checked = [], {"paths": 0, "names": 0, "tests": 0, "identifiers": 0}
    for tok in tokens:
        if _PATH.fullmatch(tok):
            kind, problem = "paths", _path_problem(tok)
        elif _DOTTED.fullmatch(tok) and tok.split(".")[-1] not in _FILE_SUFFIXES:
            first = tok.split(".")[0]
            if first in _NOT_OURS:
                continue
            kind = "names"
            problem = _name_problem(tok, names) if first in names else f"{tok}: {first} is no module or name of ours"
        elif _TEST.fullmatch(tok):
            kind, problem = "tests", None if tok in tests else f"{tok}: no such test in tests/"
        elif _IDENTIFIER.fullmatch(tok) and tok not in _PLACEHOLDERS:  # a method, field or list named bare
            kind = "identifiers"
            problem = None if re.search(rf"\b{tok}\b", sources) else f"{tok}: named nowhere in the sources"
        else:
            continue
        checked[kind] += 1
        if problem:
            problems.append(problem)
    assert not problems, "docs/maintaining.md names what is not there:\n" + "\n".join(problems)
    # the rules still see the guide (a change of its style could make them match nothing)
    assert checked["paths"] >= 60 and checked["names"] >= 60 and checked["tests"] >= 10 and checked["identifiers"] >= 20, \
        checked

    links = [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not t.startswith(("http://", "https://", "#"))]
    broken = [t for t in links if not (MAINTAINING.parent / t.split("#")[0]).exists()]
    assert links and not broken, f"docs/maintaining.md links to what is not there: {broken}"

    cli = [line.split()[1:] for line in lines if line.startswith("pagar-bench ")]
    scripts = [line.split() for line in lines if line.startswith(("python ", "bash "))]
    assert cli and scripts and len(cli) + len(scripts) == len(lines), lines
    _check_commands(cli, scripts, "docs/maintaining.md")
