"""Gymnasium wrappers: how a task's success and a learned reward reach an agent."""

from pagar_bench.wrappers.learned_reward import LearnedRewardWrapper, VecLearnedReward
from pagar_bench.wrappers.minigrid_view import EgocentricView
from pagar_bench.wrappers.success import SuccessInfo

__all__ = ["EgocentricView", "LearnedRewardWrapper", "SuccessInfo", "VecLearnedReward"]
