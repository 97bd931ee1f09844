"""``densevo batch``: many sequences and parameter sweeps as Ray tasks.

- :mod:`densevo.batch.plan`: the plan file, its grid expansion into :class:`JobSpec` s.
- :mod:`densevo.batch.job`: one job, through the ``densevo run`` code path, into its folder.
- :mod:`densevo.batch.runner`: the jobs as Ray tasks (local Ray or a cluster by address).
- :mod:`densevo.batch.summary`: the summary table (CSV, markdown) and the ATE plot.

Ray is an optional dependency (``pip install 'densevo[batch]'``); only the runner imports it.
"""

from .job import JobResult, finished, run_job
from .plan import JobSpec, Plan, read_plan
from .runner import BatchResult, RayMissingError, run_jobs
from .summary import write_summary

__all__ = [
    "BatchResult",
    "JobResult",
    "JobSpec",
    "Plan",
    "RayMissingError",
    "finished",
    "read_plan",
    "run_job",
    "run_jobs",
    "write_summary",
]
