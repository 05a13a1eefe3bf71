"""Parkour: CPPN ground and ceiling, creepers, climbing and water, for walkers, climbers, the fish and the amphibian."""

from env_service.parkour.tasks import OPTION_NAMES, PARAM_NAMES

__all__ = ["OPTION_NAMES", "PARAM_NAMES"]
