"""Every experiment of the TeachMyAgent paper as data: ``experiments.toml`` and its typed loader.

    from benchmark.catalogue import load_catalogue, get_experiment, PROFILES, RunSpec
    runs = get_experiment("forgetting_student").runs(profile="quick", teachers=["alp_gmm"])
    client.create(**runs[0].create_kwargs())

Profiles (``PROFILES``): ``paper`` (the paper's scale), ``quick`` (a laptop in hours), ``smoke``
(minutes, for tests).  Experiments: ``stump_tracks`` (Table 3), the five challenges
``mostly_unfeasible``, ``mostly_trivial``, ``forgetting_student``, ``rugged_difficulty``,
``diverse_students`` (Tables 4-6), ``parkour`` (Table 7, not runnable yet) and ``grid_search``
(Table 2).
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

from .loading import (DATA_FILE, _builtin, catalogue_from_dict, check_students, get_experiment, get_profile,
                      load_catalogue, read_catalogue_file)
from .model import LEVELS, CatalogueError, Experiment, ExperimentUnavailableError, Profile, RunSpec, StudentVariant

PROFILES: Mapping[str, Profile] = MappingProxyType(dict(_builtin()[0]))

__all__ = ["DATA_FILE", "LEVELS", "PROFILES", "CatalogueError", "Experiment", "ExperimentUnavailableError",
           "Profile", "RunSpec", "StudentVariant", "catalogue_from_dict", "check_students", "get_experiment",
           "get_profile", "load_catalogue", "read_catalogue_file"]
