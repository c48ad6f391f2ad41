"""Block -> planned move (pure): the machine's limits and the job's profile order."""
from __future__ import annotations

import numpy as np

from motion.moves import LineMove, plan_line
from motion.profiles import ORDERS, Limits
from protocol.config import MachineConfig


def machine_limits(cfg: MachineConfig) -> tuple[Limits, list[Limits]]:
    return Limits(*cfg.path_limits), [Limits(*ax.limits) for ax in cfg.axes]


def plan_block(cfg: MachineConfig, profile: str, kind: str, start: np.ndarray,
               end: np.ndarray, feed: float | None) -> LineMove:
    """A rest-to-rest line; rapids run at the machine's rapid velocity."""
    path, axes = machine_limits(cfg)
    speed = cfg.section("machine")["rapid_velocity"] if kind == "rapid" else feed
    return plan_line(start, end, ORDERS[profile], path, axes, speed)
