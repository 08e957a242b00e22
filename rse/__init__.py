"""rse: Reward Estimation via State Prediction, an executable replication."""

from rse.demos import Demos
from rse.envs import register_envs
from rse.errors import RseInputError
from rse.models import fit_state_model, load_state_model
from rse.own_task import imitate, load_agent, load_reward
from rse.rewards import EstimatedReward, EstimatedRewardWrapper, VecEstimatedReward

register_envs()

__version__ = "0.1.0"

__all__ = [
    "Demos",
    "EstimatedReward",
    "EstimatedRewardWrapper",
    "RseInputError",
    "VecEstimatedReward",
    "fit_state_model",
    "imitate",
    "load_agent",
    "load_reward",
    "load_state_model",
]
