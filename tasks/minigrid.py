"""The MiniGrid family: DoorKey, SimpleCrossing, LavaCrossing, FourRooms.

Observation: the 7x7x3 symbolic egocentric view (what the paper's agents see), actions
MiniGrid's 7 discrete actions, horizon MiniGrid's own ``max_steps``. Success: the agent
stands on the goal cell when the episode ends (lava and time-outs are failures).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pagar_bench.tasks.spec import EpisodeOutcome, TaskSpec

# PAGAR name -> (MiniGrid id, horizon = MiniGrid's max_steps, default training frames)
MINIGRID_TASKS: dict[str, tuple[str, int, int]] = {
    "DoorKey-5x5": ("MiniGrid-DoorKey-5x5-v0", 250, 200_000),
    "DoorKey-6x6": ("MiniGrid-DoorKey-6x6-v0", 360, 600_000),
    "DoorKey-8x8": ("MiniGrid-DoorKey-8x8-v0", 640, 2_000_000),
    "SimpleCrossingS9N1": ("MiniGrid-SimpleCrossingS9N1-v0", 324, 2_000_000),
    "SimpleCrossingS9N2": ("MiniGrid-SimpleCrossingS9N2-v0", 324, 2_000_000),
    "SimpleCrossingS9N3": ("MiniGrid-SimpleCrossingS9N3-v0", 324, 4_000_000),
    "LavaCrossingS9N1": ("MiniGrid-LavaCrossingS9N1-v0", 324, 2_000_000),
    "FourRooms": ("MiniGrid-FourRooms-v0", 100, 4_000_000),
}


def reached_goal(outcome: EpisodeOutcome) -> bool:
    """Success predicate of the MiniGrid tasks: the episode ended with the agent on the goal."""
    env = outcome.env
    cell = env.grid.get(*env.agent_pos)
    return bool(outcome.terminated and cell is not None and cell.type == "goal")


def make_minigrid(minigrid_id: str, **kwargs: Any) -> gym.Env:
    """The MiniGrid env with its observation replaced by the egocentric view."""
    from pagar_bench.wrappers.minigrid_view import EgocentricView

    import minigrid  # noqa: F401  (registers the MiniGrid-* ids)

    return EgocentricView(gym.make(minigrid_id, **kwargs).unwrapped)


def minigrid_specs() -> list[TaskSpec]:
    specs = []
    for name, (minigrid_id, horizon, frames) in MINIGRID_TASKS.items():
        specs.append(
            TaskSpec(
                id=f"PAGAR/{name}-v0",
                family="minigrid",
                make_base=lambda _mid=minigrid_id, **kw: make_minigrid(_mid, **kw),
                success=reached_goal,
                success_doc="agent on the goal cell at episode end",
                horizon=horizon,
                acceptance=0.9,
                expert="minigrid-planner",
                budgets={"frames": frames},
                description=f"{minigrid_id}, 7x7x3 symbolic egocentric view",
            )
        )
    return specs
