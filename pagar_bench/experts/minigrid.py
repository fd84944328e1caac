"""Scripted MiniGrid expert: shortest action plans through key, door and goal.

The planner reads the env's true state (``env.unwrapped``: grid, agent position and
direction, carried object) on every call and searches breadth-first over

    (cell, direction, world)

where *world* packs what pickups and toggles can change: which key the agent carries,
which keys still lie on the floor, which doors are open. Every action (turn, forward,
pickup, toggle) costs one step, so the first action of a BFS-shortest path is the first
action of a shortest plan, and following it call after call executes a shortest plan
(each optimal action lowers the remaining distance by exactly one). Nothing is
remembered between calls: after a random action taken by someone else (an epsilon-noisy
demo recorder), or a ``reset`` to a new layout, the next call plans from where things are.

Modelled: walls, lava and other non-overlappable objects (balls, boxes) block; a key
on the floor blocks its cell until picked up; a closed door opens with ``toggle``, a
locked one only while carrying a key of its colour; the episode ends on entering a goal.
Not modelled, because no PAGAR task needs them: dropping an object (so a plan never
swaps one carried object for another) and closing doors. With no plan (the goal
unreachable from the current state) the planner answers ``done``, a no-op.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym

from pagar_bench.errors import PagarBenchError

LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)

# Expansion order; among equally short plans, the first found wins (forward first).
_ORDER = (FORWARD, LEFT, RIGHT, PICKUP, TOGGLE)
_MOVES = (FORWARD, LEFT, RIGHT)  # enough where there is no key and no door

# MiniGrid's DIR_TO_VEC: 0 east (+x), 1 south (+y), 2 west (-x), 3 north (-y).
_DX = (1, 0, -1, 0)
_DY = (0, 1, 0, -1)

# Static cell kinds; keys and doors get their own codes: _KEY + i, _DOOR + j.
_FREE, _BLOCK, _GOAL = 0, 1, 2
_KEY = 1 << 8
_DOOR = 1 << 16

# Carried-object codes in the world word: nothing, something that is not a key (it can
# neither unlock nor be put down in a plan), the key held at planning time, floor key i.
_CARRY_NONE, _CARRY_OTHER, _CARRY_HELD, _CARRY_FLOOR = 0, 1, 2, 3


class MiniGridPlanner:
    """Shortest-plan expert for MiniGrid tasks (DoorKey, SimpleCrossing, LavaCrossing, FourRooms).

    Args:
        env: a Gymnasium env whose ``unwrapped`` is a minigrid ``MiniGridEnv``; it may be
            wrapped. The planner reads its state, it never steps it.

    Call ``planner(obs)`` for the next action (an ``int`` in MiniGrid's action set). The
    observation is ignored: the plan comes from the true state of ``env.unwrapped``.
    """

    def __init__(self, env: gym.Env):
        base = env.unwrapped
        if not all(hasattr(base, a) for a in ("grid", "agent_dir", "carrying")):
            raise PagarBenchError(
                f"MiniGridPlanner needs a MiniGrid env, got {type(base).__name__}; "
                "use it only on minigrid tasks (family 'minigrid')"
            )
        self.env = env

    def __call__(self, obs: Any = None) -> int:
        action, _ = self.plan()
        return action

    def plan(self) -> tuple[int, int | None]:
        """``(first action, number of steps)`` of a shortest plan from the current state.

        ``(DONE, None)`` when no plan reaches a goal, ``(DONE, 0)`` on a goal already.
        """
        base = self.env.unwrapped
        grid = base.grid
        width, height = grid.width, grid.height
        cells = grid.grid
        n = width * height

        kind = [_FREE] * n
        key_colors: list[str] = []
        door_locked: list[bool] = []
        door_colors: list[str] = []
        open_mask = 0
        for i, obj in enumerate(cells):
            if obj is None:
                continue
            t = obj.type
            if t == "goal":
                kind[i] = _GOAL
            elif t == "key":
                kind[i] = _KEY + len(key_colors)
                key_colors.append(obj.color)
            elif t == "door":
                j = len(door_colors)
                kind[i] = _DOOR + j
                door_colors.append(obj.color)
                door_locked.append(bool(obj.is_locked))
                if obj.is_open:
                    open_mask |= 1 << j
            elif not obj.can_overlap() or t == "lava":
                kind[i] = _BLOCK
        if _GOAL not in kind:
            return DONE, None

        carrying = base.carrying
        if carrying is None:
            carry = _CARRY_NONE
        elif carrying.type == "key":
            carry = _CARRY_HELD
        else:
            carry = _CARRY_OTHER
        held_color = carrying.color if carry == _CARRY_HELD else None

        n_keys, n_doors = len(key_colors), len(door_colors)
        floor_shift = n_doors  # world = carry << (n_keys + n_doors) | floor_keys << n_doors | open
        carry_shift = n_keys + n_doors
        world = (carry << carry_shift) | (((1 << n_keys) - 1) << floor_shift) | open_mask

        x0, y0 = (int(c) for c in base.agent_pos)
        d0 = int(base.agent_dir)
        p0 = y0 * width + x0
        if kind[p0] == _GOAL:
            return DONE, 0

        def carried_key_color(w: int) -> str | None:
            c = w >> carry_shift
            if c == _CARRY_HELD:
                return held_color
            if c >= _CARRY_FLOOR:
                return key_colors[c - _CARRY_FLOOR]
            return None

        # BFS; each frontier entry carries the first action of the shortest path that
        # reached it. Visited states pack as ((world * n + cell) << 2) | dir.
        order = _ORDER if n_keys or n_doors else _MOVES
        start = ((world * n + p0) << 2) | d0
        seen = {start}
        frontier = deque([(p0, d0, world, 0, -1)])
        while frontier:
            p, d, w, dist, act0 = frontier.popleft()
            x, y = p % width, p // width
            fx, fy = x + _DX[d], y + _DY[d]
            q = fy * width + fx if 0 <= fx < width and 0 <= fy < height else -1
            kq = kind[q] if q >= 0 else _BLOCK
            for a in order:
                np_, nd, nw = p, d, w
                if a == FORWARD:
                    if kq == _BLOCK:
                        continue
                    if kq >= _DOOR:
                        if not (w >> (kq - _DOOR)) & 1:
                            continue
                    elif kq >= _KEY and (w >> (floor_shift + kq - _KEY)) & 1:
                        continue
                    if kq == _GOAL:
                        return (a if act0 < 0 else act0), dist + 1
                    np_ = q
                elif a == LEFT:
                    nd = (d - 1) & 3
                elif a == RIGHT:
                    nd = (d + 1) & 3
                elif a == PICKUP:
                    if not (_KEY <= kq < _DOOR) or w >> carry_shift != _CARRY_NONE:
                        continue
                    k = kq - _KEY
                    if not (w >> (floor_shift + k)) & 1:
                        continue
                    nw = (w & ~(1 << (floor_shift + k))) | ((_CARRY_FLOOR + k) << carry_shift)
                else:  # TOGGLE: only ever to open a door
                    if kq < _DOOR:
                        continue
                    j = kq - _DOOR
                    if (w >> j) & 1:
                        continue
                    if door_locked[j] and carried_key_color(w) != door_colors[j]:
                        continue
                    nw = w | (1 << j)
                s = ((nw * n + np_) << 2) | nd
                if s in seen:
                    continue
                seen.add(s)
                frontier.append((np_, nd, nw, dist + 1, a if act0 < 0 else act0))
        return DONE, None
