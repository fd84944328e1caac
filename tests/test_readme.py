"""The README's and the docs' Python snippets run as written (a newcomer pastes exactly those).

Every ```python block of a page (the README, docs/tasks.md, docs/learners.md) is executed in
order in one namespace per page, in a temporary folder, with the stand-ins the snippets
leave to the reader (``env_or_task``, ``policy``), and every ``.learn(frames)`` call cut to
one rollout. The values the snippets show (bare expressions) are kept and checked against
what their comments promise. Their shell commands parse with the CLI's own parser or name
scripts and flags that exist, their links (anchors included) lead somewhere, and the README
opens with the two set-up commands.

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
import subprocess
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"
DOCS = README.parent / "docs"
MAINTAINING = DOCS / "maintaining.md"
#: the pages whose Python blocks run here, and the number of blocks each has checks for
PYTHON_PAGES = {README: 3, DOCS / "tasks.md": 2, DOCS / "learners.md": 2}
#: the user's pages (the maintainer's guide has its own test), whose shell commands are checked together
USER_PAGES = [README] + sorted(p for p in DOCS.glob("*.md") if p != MAINTAINING)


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


def _run_blocks(path: Path, ns: dict, before=None) -> list[list]:
    """Run the Python blocks of ``path`` in ``ns``, in order (``before(i, ns)`` ahead of block
    ``i``, from 1); what each block shows, block by block."""
    blocks = _fenced("python", path)
    assert len(blocks) == PYTHON_PAGES[path], \
        f"a Python block was added to or taken from {path.name}: give it its checks in tests/test_readme.py"
    shown_by_block = []
    for i, code in enumerate(blocks, 1):
        if before:
            before(i, ns)
        ns["_shown"] = []
        tree = ast.fix_missing_locations(_Shown().visit(ast.parse(code)))
        exec(compile(tree, f"{path.relative_to(README.parent)} python block {i}", "exec"), ns)
        shown_by_block.append(ns["_shown"])
    return shown_by_block


def test_readme_python_blocks_run_as_written(tmp_path, monkeypatch):
    """The README's three examples: a task and its acceptance check; PAGAR trained and its
    reward saved; a fresh SB3 PPO trained on that reward through ``VecLearnedReward``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv, VecNormalize

    from pagar_bench.reward import LearnedReward
    from pagar_bench.wrappers import VecLearnedReward

    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    shown_by_block = _run_blocks(README, ns)

    # block 1: a task, an episode to its end with the predicate's verdict, the spec, the expert's acceptance
    is_success, summary, result = shown_by_block[0]
    assert isinstance(is_success, bool) and is_success == ns["info"]["is_success"]
    assert ns["terminated"] or ns["truncated"]
    assert summary["id"] == "PAGAR/DoorKey-6x6-v0" and 0 < summary["acceptance"] <= 1
    assert ns["obs"].shape == (7, 7, 3) and ns["obs"].dtype == np.uint8
    assert result.episodes == 100 and result.success_rate == 1.0 and result.acceptable
    assert result.ci_low < 1.0 == result.ci_high

    # block 2: a PAGAR-GAIL learner (one rollout here), its protagonist, saved with its reward
    trained, policy = shown_by_block[1][:2]
    learner = ns["learner"]
    assert trained is learner and type(learner).__name__ == "PAGAR" and learner.algo == "pagar-gail"
    assert learner.frames > 0
    assert isinstance(policy, PPO) and policy is learner.policy
    assert (tmp_path / "runs/pagar/learner.json").is_file() and (tmp_path / "runs/pagar/reward").is_dir()
    obs, _ = gym.make("PAGAR/DoorKey-5x5-v0").reset(seed=0)
    assert learner.policy.predict(obs, deterministic=True)[0] in range(7)

    # block 3: the saved reward, served as its card says (a MiniGrid discriminator: the cost), is all a
    # fresh SB3 PPO sees; judged by the predicate
    reward, venv, agent = ns["reward"], ns["venv"], ns["agent"]
    assert isinstance(reward, LearnedReward) and reward.transform == "log(1-D)"
    assert reward.task == "PAGAR/DoorKey-5x5-v0" and reward.algorithm == learner.algo
    # the agent learns from the learned reward normalised (VecNormalize over VecLearnedReward)
    assert isinstance(venv, VecNormalize) and venv.norm_reward and not venv.norm_obs
    assert isinstance(venv.venv, VecLearnedReward) and isinstance(venv.venv.venv, VecEnv) and venv.num_envs == 16
    assert isinstance(agent, PPO) and agent.get_env() is not None and agent.num_timesteps > 0
    venv = venv.venv
    venv.reset()
    _, r, _, infos = venv.step(np.zeros(venv.num_envs, dtype=np.int64))
    assert np.isfinite(r).all() and (r <= 0).all()  # a cost: log(1-D) <= 0
    assert all(info["original_reward"] == 0.0 for info in infos)  # the env's own reward, kept aside
    learned, result = shown_by_block[2]
    assert learned is agent
    assert result.episodes == 100 and 0.0 <= result.success_rate <= 1.0 and result.task == "PAGAR/DoorKey-5x5-v0"


def test_docs_tasks_python_blocks_run_as_written(tmp_path, monkeypatch):
    """docs/tasks.md: the suite (an env, a spec, a task of the user's own env) and demonstrations."""
    from pagar_bench.demos import Demonstrations

    monkeypatch.chdir(tmp_path)
    ns: dict = {"policy": lambda obs: int(obs[2] > 0)}  # a callable obs -> action (push the way the pole leans)

    def before(i: int, ns: dict) -> None:
        if i == 2:
            ns["env_or_task"] = ns["task"]  # the user's own env: the CartPole task block 1 makes

    shown_by_block = _run_blocks(DOCS / "tasks.md", ns, before)

    # block 1: tasks, the env, the spec, a task of the user's own env
    summary = next(v for v in shown_by_block[0] if isinstance(v, dict))
    assert summary["id"] == "PAGAR/DoorKey-6x6-v0" and 0 < summary["acceptance"] <= 1
    assert ns["env"].observation_space.shape == (7, 7, 3) and ns["env"].action_space.n == 7
    assert ns["task"].id == "CartPole-v1" and ns["task"].acceptance == 0.9

    # block 2: cached optimal demonstrations, their transitions, a recording on the user's env
    assert isinstance(ns["d"], Demonstrations) and len(ns["d"]) == 10
    transitions, recorded = shown_by_block[1]
    steps = ns["d"].num_steps
    assert transitions.observations.shape == transitions.next_observations.shape == (steps, 7, 7, 3)
    assert transitions.actions.shape == transitions.terminated.shape == (steps,)
    assert int(transitions.episode_end.sum()) == 10 == int(transitions.terminated.sum())  # optimal: all reach the goal
    assert isinstance(recorded, Demonstrations) and len(recorded) == 5 and recorded.task_id == "CartPole-v1"


def test_docs_learners_python_blocks_run_as_written(tmp_path, monkeypatch):
    """docs/learners.md: a PAGAR learner saved and loaded; its reward through ``LearnedRewardWrapper``."""
    from stable_baselines3 import PPO

    from pagar_bench.reward import LearnedReward
    from pagar_bench.wrappers import LearnedRewardWrapper

    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    shown_by_block = _run_blocks(DOCS / "learners.md", ns)

    # block 1: a PAGAR learner (one rollout here), its protagonist and reward, saved and loaded
    learner = ns["learner"]  # the one Learner.load rebuilt
    policy, reward, saved = shown_by_block[0]
    assert isinstance(policy, PPO) and isinstance(reward, LearnedReward)
    assert Path(saved).resolve() == tmp_path / "runs/pg"
    assert (tmp_path / "runs/pg/learner.json").is_file() and (tmp_path / "runs/pg/reward").is_dir()
    assert type(learner).__name__ == "PAGARGAIL" and learner.frames > 0
    obs, _ = gym.make("PAGAR/DoorKey-5x5-v0").reset(seed=0)
    assert learner.policy.predict(obs, deterministic=True)[0] in range(7)

    # block 2: the reward loads against the env's spaces; the wrapper keeps the env's own reward
    assert isinstance(ns["reward"], LearnedReward)
    env = ns["env"]
    assert isinstance(env, LearnedRewardWrapper)
    env.reset(seed=0)
    _, r, _, _, info = env.step(0)
    assert np.isfinite(r) and info["original_reward"] == 0.0
    PPO("MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0).learn(32)  # trains on it unchanged


def _command_lines(path: Path = README) -> list[str]:
    """The shell commands of ``path`` (the README): comments dropped, continuation lines
    joined, optional ``[--flag value]`` parts kept as flags (they are options a reader may add)."""
    lines = []
    for block in _fenced("bash", path):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s#.*$", "", line).replace("[", "").replace("]", "").strip()
            lines += [part.strip() for part in line.split("&&") if part.strip()]
    return lines


def _env_sh_torch() -> str:
    """The torch pin ``scripts/env.sh`` installs first."""
    (pin,) = set(re.findall(r'pip_install "(torch==[\w.]+)"', (README.parent / "scripts" / "env.sh").read_text()))
    return pin


def _check_pip(lines: list[str], where: str) -> None:
    """``pip install`` lines install torch at the set-up scripts' pin, or this package with
    extras ``pyproject.toml`` declares."""
    extras = set(tomllib.loads((README.parent / "pyproject.toml").read_text())["project"]["optional-dependencies"])
    for line in lines:
        args = line.split()[2:]
        assert line.split()[:2] == ["pip", "install"] and args, f"{where}: {line}"
        if args[0].startswith("torch"):
            assert args == [_env_sh_torch()], f"{where}: {line} is not the pin of scripts/env.sh"
            continue
        assert args[0] == "-e" and len(args) == 2, f"{where}: {line}"
        target = args[1].strip("\"'")
        named = re.fullmatch(r"\.(?:\[([\w,-]+)\])?", target)
        assert named, f"{where}: {line} installs something other than this package"
        assert set(filter(None, (named.group(1) or "").split(","))) <= extras, f"{where}: {line}: no such extra"


def test_readme_commands_name_what_exists():
    """Every ``pagar-bench`` command of the README and the user's docs parses with the CLI's
    own parser, every script they run exists and knows the flags it is given, and every
    ``pip install`` installs torch at the set-up scripts' pin or this package."""
    lines = [line for page in USER_PAGES for line in _command_lines(page)]
    cli = [line.split()[1:] for line in lines if line.startswith("pagar-bench ")]
    scripts = [line.split() for line in lines if line.startswith(("python ", "bash "))]
    pip = [line for line in lines if line.startswith("pip ")]
    assert len(cli) >= 8 and len(scripts) >= 10 and len(cli) + len(scripts) + len(pip) == len(lines), lines
    _check_commands(cli, scripts, "README and docs")
    _check_pip(pip, "README and docs")


def test_readme_opens_with_the_two_set_up_commands():
    """The README's first code block, before any section, is the demo and the tests, each a
    script that does its own set-up; then ``pip install`` with torch at the scripts' pin."""
    text = README.read_text()
    first = re.search(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M)
    assert first.group(1) == "bash" and "\n## " not in text[:first.start()], "the set-up commands come first"
    commands = [re.sub(r"\s#.*$", "", line).strip() for line in first.group(2).splitlines()]
    assert commands == ["bash scripts/demo.sh", "bash scripts/test.sh"]
    for script in ("demo.sh", "test.sh"):
        assert 'source "$(dirname "${BASH_SOURCE[0]}")/env.sh"' in (README.parent / "scripts" / script).read_text()
    pip = [line for line in _command_lines() if line.startswith("pip ")]
    assert pip and pip[0] == f"pip install {_env_sh_torch()}" and any(" -e ." in line for line in pip[1:]), pip


def _slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    text = re.sub(r"`|\*\*|\[([^]]*)\]\([^)]*\)", lambda m: m.group(1) or "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file's headings (duplicates numbered as GitHub does)."""
    seen: dict[str, int] = {}
    anchors = set()
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    for heading in re.findall(r"^#{1,6} (.+)$", text, flags=re.M):
        slug = _slug(heading)
        anchors.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


def test_readme_and_docs_links_lead_somewhere():
    """Every relative link of the README and of docs/*.md names a file or folder of the
    repository and, with ``#anchor``, a heading of that Markdown file; and every
    ``README.md#...`` or ``docs/*.md#...`` the repository's code, scripts and tests name does
    too (a section that moves takes its links with it)."""
    root = README.parent
    problems, checked = [], 0
    for page in [README] + sorted(DOCS.glob("*.md")):
        text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            checked += 1
            file, _, anchor = target.partition("#")
            dest = (page.parent / file).resolve() if file else page
            if not dest.exists():
                problems.append(f"{page.relative_to(root)}: {target}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                problems.append(f"{page.relative_to(root)}: {target}: no such heading")
    try:
        tracked = subprocess.run(["git", "ls-files", "pagar_bench", "tasks", "wrappers", "scripts", "benchmarks",
                                  "tests", ".ci"], cwd=root, capture_output=True, text=True, check=True,
                                 timeout=60).stdout.split()
    except (OSError, subprocess.SubprocessError):  # no git: the files as they are
        tracked = [p.relative_to(root).as_posix() for folder in ("pagar_bench", "tasks", "wrappers", "scripts",
                                                                   "benchmarks", "tests") for p in (root / folder).rglob("*")]
    for name in tracked:
        path = root / name
        if path.suffix not in (".py", ".sh", ".md", ".txt", ".toml", ".json") or not path.is_file() \
                or "leaderboards" in path.parts:
            continue
        for file, anchor in re.findall(r"((?:docs/)?[\w-]+\.md)#([\w-]+)", path.read_text(errors="replace")):
            dest = root / file
            checked += 1
            if dest.is_file() and anchor not in _anchors(dest):
                problems.append(f"{name}: {file}#{anchor}: no such heading")
    assert checked >= 20 and not problems, "\n".join(problems)

def _check_commands(cli: list[list[str]], scripts: list[list[str]], where: str) -> None:
    """``cli``: ``pagar-bench`` argument lists, each parsed by the CLI's own parser with its
    flags spelled out; ``scripts``: ``python|bash PATH ARGS`` lines, each PATH a file of the
    repository (or ``python -m MODULE ARGS``, a module of the package) whose source names
    every ``--flag`` it is given."""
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
        if path == "-m":
            module, *argv = argv
            found = importlib.util.find_spec(module)
            assert found is not None and found.origin, f"{where}: no module {module}"
            path = Path(found.origin).relative_to(root).as_posix()  # a module of this checkout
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
