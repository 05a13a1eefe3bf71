"""Environments (Stump Tracks, Parkour) on pymunk with the gymnasium API, and env workers."""

ENV_ID = "tma/StumpTracks-v0"

try:  # gymnasium and pymunk are the optional "env" extra; test-set loading works without them
    import gymnasium as _gym
except ImportError:  # pragma: no cover
    _gym = None

if _gym is not None and ENV_ID not in _gym.registry:
    _gym.register(
        id=ENV_ID,
        entry_point="env_service.stump_tracks:StumpTracksEnv",
        max_episode_steps=2000,
    )
