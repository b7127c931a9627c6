"""Jobs: long work (fits, simulations) run off the request path, by an in-process worker or,
with ``FORCESKILL_BROKER_URL``, by Dramatiq workers on Redis; idempotent on a key."""

from forceskill.services.jobs.registry import JobHandler, Progress, job_handler
from forceskill.services.jobs.submit import get_job, submit_job

__all__ = ["JobHandler", "Progress", "get_job", "job_handler", "submit_job"]
