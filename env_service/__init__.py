"""Environments (Stump Tracks, Parkour) on pymunk with the gymnasium API, and env workers."""

ENV_ID = "tma/StumpTracks-v0"
PARKOUR_ENV_ID = "tma/Parkour-v0"

try:  # gymnasium and pymunk are the optional "env" extra; test-set loading works without them
    import gymnasium as _gym
except ImportError:  # pragma: no cover
    _gym = None

if _gym is not None:
    for _id, _entry in ((ENV_ID, "env_service.stump_tracks:StumpTracksEnv"),
                        (PARKOUR_ENV_ID, "env_service.parkour.env:ParkourEnv")):
        if _id not in _gym.registry:
            _gym.register(id=_id, entry_point=_entry, max_episode_steps=2000)
