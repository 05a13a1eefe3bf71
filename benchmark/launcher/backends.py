"""Where the seeds run: a local pool of student processes, or Ray tasks on a cluster.

Both schedule :func:`benchmark.launcher.job.run_one` and yield its results as they finish.

* ``local`` (default): ``concurrent.futures.ThreadPoolExecutor`` with ``jobs`` threads, each
  supervising one ``tma student train`` process at a time.
* ``ray`` (``pip install '.[ray]'``): one Ray task per seed (``num_cpus`` each), on the cluster
  at ``address`` (``auto``: the one this machine belongs to; None: a local Ray instance). The
  workers must reach the daemon's endpoint and see the run directory at the same path (a shared
  filesystem), and have this package installed.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from typing import Any, Iterator, Sequence

from .job import JobOptions, allow_starts, run_one, stop_all


class LocalBackend:
    name = "local"

    def __init__(self, jobs: int = 1):
        if jobs < 1:
            raise ValueError("--jobs must be >= 1")
        self.jobs = jobs

    def run(self, specs: Sequence[dict[str, Any]], bench_dir: str, options: JobOptions) -> Iterator[dict[str, Any]]:
        allow_starts()
        with ThreadPoolExecutor(max_workers=self.jobs, thread_name_prefix="bench-seed") as pool:
            pending: set[Future] = {pool.submit(run_one, spec, bench_dir, options) for spec in specs}
            try:
                while pending:
                    done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
                    for future in done:
                        yield future.result()
            except BaseException:
                for future in pending:
                    future.cancel()
                stop_all()
                raise

    def stop(self) -> None:
        stop_all()


class RayBackend:
    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: float = 1.0, init_kwargs: dict[str, Any] | None = None):
        try:
            import ray
        except ImportError as e:
            raise ImportError("the Ray backend needs Ray: pip install '.[ray]'") from e
        self.ray = ray
        self.address, self.num_cpus = address, num_cpus
        self.init_kwargs = dict(init_kwargs or {})
        self._refs: list[Any] = []

    def run(self, specs: Sequence[dict[str, Any]], bench_dir: str, options: JobOptions) -> Iterator[dict[str, Any]]:
        ray = self.ray
        if not ray.is_initialized():
            ray.init(address=self.address, include_dashboard=False, log_to_driver=False, **self.init_kwargs)
        task = ray.remote(num_cpus=self.num_cpus, max_retries=0)(run_one)
        run_ids = {}
        for spec in specs:
            run_ids[task.remote(spec, bench_dir, options)] = spec["run_id"]
        self._refs = list(run_ids)
        pending = list(self._refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.TaskCancelledError:  # stop(): its student checkpointed
                        yield {"run_id": run_ids[ref], "status": "interrupted"}
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        for ref in self._refs:
            self.ray.cancel(ref)  # KeyboardInterrupt in the task: its student checkpoints and exits
