"""Task specifications: an env, a binary success predicate and an acceptance rule.

A *task* in the PAGAR sense (Zhou & Li, 2024, Definition 1) is an environment together
with a set of acceptable policies: here a policy is acceptable when its success rate on
held-out episodes reaches the task's threshold ``acceptance``. Success of one episode is a
predicate over how the episode ended (:class:`EpisodeOutcome`), never a reward threshold
hidden in user code.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Callable

import gymnasium as gym

from pagar_bench.errors import PagarBenchError, UnknownTaskError
from pagar_bench.wrappers.success import EpisodeOutcome, SuccessInfo, SuccessPredicate

__all__ = ["EpisodeOutcome", "SuccessPredicate", "TaskSpec", "all_specs", "make_task", "register", "spec"]


@dataclass
class TaskSpec:
    """Everything that defines a task.

    Attributes:
        id: the env id (``PAGAR/<Name>-v0`` for the suite).
        family: ``"minigrid"``, ``"mujoco"``, ``"robotics"`` or ``"custom"``.
        make_base: builds the underlying env (observation already in the task's form).
        success: the success predicate of one episode.
        success_doc: the predicate in words (shown by ``pagar-bench tasks``).
        horizon: maximum episode length.
        acceptance: threshold ``p`` on the held-out success rate (Definition 1).
        expert: name of the expert that makes demonstrations (see ``pagar_bench.experts``).
        budgets: default budgets (``frames``: total env frames of a training run, ...).
        description: one line on what the task is.
    """

    id: str
    family: str
    make_base: Callable[..., gym.Env]
    success: SuccessPredicate
    success_doc: str
    horizon: int
    acceptance: float = 0.9
    expert: str | None = None
    budgets: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if not 0.0 < self.acceptance <= 1.0:
            raise PagarBenchError(f"task {self.id}: acceptance threshold must be in (0, 1], got {self.acceptance}")
        if self.horizon <= 0:
            raise PagarBenchError(f"task {self.id}: horizon must be positive, got {self.horizon}")

    def make(self, **kwargs: Any) -> gym.Env:
        """A fresh env of this task, with ``info["is_success"]`` on every episode's last step."""
        return SuccessInfo(self.make_base(**kwargs), self.success)

    def summary(self) -> dict[str, Any]:
        """The JSON-able part of the spec (for run records and ``pagar-bench tasks``)."""
        return {
            "id": self.id,
            "family": self.family,
            "horizon": self.horizon,
            "success": self.success_doc,
            "acceptance": self.acceptance,
            "expert": self.expert,
            "budgets": dict(self.budgets),
            "description": self.description,
        }


_REGISTRY: dict[str, TaskSpec] = {}


def register(task: TaskSpec, *, gym_register: bool = True, overwrite: bool = False) -> TaskSpec:
    """Add ``task`` to the suite (and to Gymnasium's registry, so ``gym.make(task.id)`` works)."""
    if task.id in _REGISTRY and not overwrite:
        raise PagarBenchError(f"task {task.id} is already registered; pass overwrite=True to replace it")
    _REGISTRY[task.id] = task
    if gym_register:
        if task.id in gym.registry and overwrite:
            del gym.registry[task.id]
        if task.id not in gym.registry:
            gym.register(id=task.id, entry_point=_make_registered, kwargs={"task_id": task.id})
    return task


def _make_registered(task_id: str, **kwargs: Any) -> gym.Env:
    return spec(task_id).make(**kwargs)


def spec(task_id: str | TaskSpec) -> TaskSpec:
    """The spec of a registered task; a :class:`TaskSpec` is returned as it is.

    Raises :class:`UnknownTaskError` naming the closest registered ids.
    """
    if isinstance(task_id, TaskSpec):
        return task_id
    if not isinstance(task_id, str):
        raise PagarBenchError(f"a task is a registered id or a TaskSpec, got {type(task_id).__name__}")
    if task_id in _REGISTRY:
        return _REGISTRY[task_id]
    # Accept the short form "DoorKey-6x6" for "PAGAR/DoorKey-6x6-v0".
    lowered = {k.lower(): v for k, v in _REGISTRY.items()}
    for candidate in (task_id, f"PAGAR/{task_id}-v0", f"PAGAR/{task_id}"):
        if candidate.lower() in lowered:
            return lowered[candidate.lower()]
    close = difflib.get_close_matches(task_id, list(_REGISTRY), n=3, cutoff=0.4)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise UnknownTaskError(f"unknown task {task_id!r}{hint} (`pagar-bench tasks` lists the suite)")


def all_specs() -> list[TaskSpec]:
    """Every registered task, in registration order."""
    return list(_REGISTRY.values())


def make_task(
    env_or_id: gym.Env | str | Callable[[], gym.Env],
    success: SuccessPredicate,
    *,
    id: str | None = None,
    horizon: int | None = None,
    acceptance: float = 0.9,
    expert: str | None = None,
    success_doc: str = "user-defined predicate",
    budgets: dict[str, Any] | None = None,
    register_as: str | None = None,
) -> TaskSpec:
    """Turn any Gymnasium env into a task the rest of the suite accepts.

    Args:
        env_or_id: a Gymnasium env id, a zero-argument factory, or an env instance. An
            instance can be made into an env only once (training with several envs
            needs a factory or an id).
        success: predicate over the :class:`EpisodeOutcome` of one episode.
        id: the task's name (defaults to the env id or ``custom/<EnvClass>``).
        horizon: maximum episode length (defaults to the env spec's ``max_episode_steps``).
        acceptance: success-rate threshold ``p`` for a policy to be acceptable.
        expert: name of a registered expert, if any.
        register_as: also register the task under this id (``gym.make`` then works).
    """
    if not callable(success):
        raise PagarBenchError("make_task(success=...) must be a callable EpisodeOutcome -> bool")
    if isinstance(env_or_id, str):
        env_id = env_or_id

        def make_base(**kw: Any) -> gym.Env:
            return gym.make(env_id, **kw)

        probe_spec = gym.spec(env_id) if env_id in gym.registry else None
        default_id = env_id
        default_horizon = probe_spec.max_episode_steps if probe_spec else None
    elif isinstance(env_or_id, gym.Env):
        instance = [env_or_id]

        def make_base(**kw: Any) -> gym.Env:
            if kw:
                raise PagarBenchError("this task wraps an env instance: it takes no make() arguments")
            if not instance:
                raise PagarBenchError(
                    "this task wraps one env instance, already in use; pass a factory "
                    "(lambda: MyEnv()) or an env id to make_task to build several copies"
                )
            return instance.pop()

        default_id = f"custom/{type(env_or_id.unwrapped).__name__}"
        default_horizon = env_or_id.spec.max_episode_steps if env_or_id.spec else None
    elif callable(env_or_id):
        factory = env_or_id

        def make_base(**kw: Any) -> gym.Env:
            return factory(**kw)

        default_id = f"custom/{getattr(factory, '__name__', 'env')}"
        default_horizon = None
    else:
        raise PagarBenchError(
            f"make_task takes an env, an env id or a factory, got {type(env_or_id).__name__}"
        )
    horizon = horizon or default_horizon
    if not horizon:
        raise PagarBenchError("make_task could not infer the horizon: pass horizon=<max episode length>")
    task = TaskSpec(
        id=register_as or id or default_id,
        family="custom",
        make_base=make_base,
        success=success,
        success_doc=success_doc,
        horizon=int(horizon),
        acceptance=acceptance,
        expert=expert,
        budgets=dict(budgets or {}),
    )
    if register_as:
        register(task, overwrite=True)
    return task
