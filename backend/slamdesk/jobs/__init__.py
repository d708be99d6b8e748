"""The pipeline as resumable stages, the job runner, and the worker that runs queued jobs."""

from .pipeline import (PIPELINE_ORDER, STAGES, JobCancelled, create_job, queue_reoptimisation, request_cancel,
                       run_job)
from .worker import Worker, recover_interrupted

__all__ = ["PIPELINE_ORDER", "STAGES", "JobCancelled", "create_job", "queue_reoptimisation", "request_cancel", "run_job",
           "Worker", "recover_interrupted"]
