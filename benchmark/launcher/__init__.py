"""The benchmark launcher: seeds of catalogue experiments run as student processes against one
teacher daemon, resumable, on a local process pool, docker compose replicas or Ray."""

from .backends import LocalBackend, RayBackend
from .job import JobOptions, run_one
from .rundir import BenchRunDir, RunDirError
from .run import launch, plan, work

__all__ = ["BenchRunDir", "JobOptions", "LocalBackend", "RayBackend", "RunDirError", "launch", "plan", "run_one",
           "work"]
